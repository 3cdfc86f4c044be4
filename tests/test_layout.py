"""Per-body layouts: validation naming each field, goal lists, on-arrival behaviours."""

import numpy as np
import pytest

from bridge.core.config import PolicyConfig, RunConfig, WorldConfig
from bridge.core.errors import ConfigError
from bridge.sim.layout import Layout
from bridge.sim.standalone import kinematic_world

R = np.array([[0.0, 0.0], [1000.0, 0.0]])
H = np.array([[1.0, 0.0], [-1.0, 0.0]])
D = np.array([[500.0, 2000.0], [1500.0, 2000.0]])


@pytest.mark.parametrize(
    "kwargs, words",
    [
        (dict(r=np.zeros((0, 2))), "layout r needs at least one body"),
        (dict(r=[[0.0, np.nan], [1, 1]]), "layout r has non-finite"),
        (dict(heading=[[1.0, 0.0]]), "layout heading must have shape [2, 2]"),
        (dict(heading=[[0.0, 0.0], [1.0, 0.0]]), "layout heading of body 0 is zero"),
        (dict(dest=[[1, 2, 3], [4, 5, 6]]), "layout dest must have shape [2, 2]"),
        (dict(W=np.zeros((2, 26, 28))), "layout W and b must be given together"),
        (dict(W=np.zeros((2, 26, 27)), b=np.zeros((2, 26))), "layout W, b must have shapes"),
        (dict(goals=([[1.0, 1.0]],)), "layout goals needs one list per body (2)"),
        (dict(goals=([[1.0, np.inf]], [])), "layout goals[0] has non-finite"),
        (dict(on_arrival="park"), "layout on_arrival[0] must be one of redraw, next, stop, leave"),
        (dict(on_arrival=("stop",)), "layout on_arrival needs one entry per body (2)"),
        (
            dict(on_arrival=None),
            "layout on_arrival must be one of redraw, next, stop, leave or one",
        ),
        (dict(W=[["a"]], b=[["b"]]), "layout W, b must be numbers"),
        (dict(goals=5), "layout goals must be a list of one [k, 2] array per body, got int"),
        (dict(goals=(5, [])), "layout goals[0] must have shape [k, 2], got []"),
        (dict(r="ab"), "layout r must be numbers"),
    ],
)
def test_every_field_is_validated_by_name(kwargs, words):
    args = {"r": R, "heading": H, "dest": D, **kwargs}
    with pytest.raises(ConfigError) as e:
        Layout(**args)
    assert words in str(e.value)


def test_unit_headings_are_kept_bit_for_bit_and_others_normalised():
    h = np.array([[0.6, 0.8], [3.0, 4.0]])
    lay = Layout(R, h, D)
    assert lay.heading[0].tobytes() == h[0].tobytes()
    np.testing.assert_allclose(lay.heading[1], [0.6, 0.8], rtol=1e-15)


def run(layout: Layout, steps: int, policy: str = "straight", size: float = 3000.0):
    cfg = RunConfig(
        world=WorldConfig(n=len(layout), size=size), seed=1, policy=PolicyConfig(policy)
    )
    c = kinematic_world(cfg, initial=layout)
    recs = [c.step() for _ in range(steps)]
    c.close()
    return c, recs


def test_goal_lists_are_driven_in_order_then_next_starts_again():
    goals = np.array([[1000.0, 0.0], [1000.0, 1000.0], [0.0, 0.0]])
    lay = Layout([[0.0, 0.0]], [[1.0, 0.0]], goals[:1], goals=(goals[1:],), on_arrival="next")
    # straight at 0.5636 per step: arrival (130) after ~1543, 1774, 2283 ... steps
    _, recs = run(lay, 9000)
    used = [tuple(r.dest[0]) for r in recs]
    order = list(dict.fromkeys(used))
    assert order == [tuple(g) for g in goals]
    changes = [k for k in range(1, len(used)) if used[k] != used[k - 1]]
    assert [used[k] for k in changes[:4]] == [
        tuple(goals[1]),
        tuple(goals[2]),
        tuple(goals[0]),
        tuple(goals[1]),
    ]


def test_leave_removes_the_body_and_stop_parks_it_as_an_obstacle():
    lay = Layout(
        R, np.array([[0.0, 1.0], [0.0, 1.0]]), R + [0.0, 600.0], on_arrival=("leave", "stop")
    )
    c, recs = run(lay, 1200)
    assert [len(r.ids) for r in recs][-1] == 0  # both gone from the driven set
    sensed = c.backend.sensed
    assert sensed.ids.tolist() == ["1"]  # the stopped one stays, at rest, where it arrived
    assert np.all(sensed.v == 0) and np.hypot(*(sensed.r[0] - (R[1] + [0, 600]))) <= 130.0
    assert c.metrics.arrivals == 2


def test_redraw_after_the_goal_list_draws_from_the_world_stream():
    lay = Layout(R[:1], H[:1], R[:1] + [300.0, 0.0], on_arrival="redraw")
    _, recs = run(lay, 400)
    drawn = {tuple(r.dest[0]) for r in recs} - {(300.0, 0.0)}
    assert len(drawn) >= 1 and all(0 <= x <= 3000 and 0 <= y <= 3000 for x, y in drawn)


def test_stop_is_refused_up_front_where_the_backend_cannot_park():
    class NoPark:  # a backend without park(): SUMO's today
        def read(self):
            raise AssertionError("refused before the backend is read")

    lay = Layout(R, H, D, on_arrival="stop")
    from bridge.sim.coupling import Coupling

    with pytest.raises(ConfigError, match="on_arrival stop needs a backend that can park"):
        Coupling(NoPark(), RunConfig(world=WorldConfig(n=2)), initial=lay)


def test_goals_as_one_array_of_equal_lists():
    lay = Layout(R, H, D, goals=np.array([[[1.0, 2.0]], [[3.0, 4.0]]]))
    assert lay.route(1).tolist() == [[1500.0, 2000.0], [3.0, 4.0]]


def test_the_python_api_is_exported():
    import bridge
    from bridge.sumo.scenario import load_scenario, resolve, scenario_layout

    assert bridge.Layout is Layout and bridge.ON_ARRIVAL == ("redraw", "next", "stop", "leave")
    assert (bridge.load_scenario, bridge.resolve_scenario, bridge.scenario_layout) == (
        load_scenario,
        resolve,
        scenario_layout,
    )
    assert set(bridge.__all__) >= {
        "Layout",
        "ON_ARRIVAL",
        "load_scenario",
        "resolve_scenario",
        "scenario_layout",
    }
