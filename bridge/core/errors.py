"""The errors every layer raises, and how the command line reports each.

- :class:`ConfigError`: bad input (a flag, a file, a value); one line, exit status 2.
- :class:`ModelDiverged`: the state turned NaN or infinite; the run ends ``diverged``
  (exit 1), its outputs and a checkpoint of the last finite state kept.
- :class:`PolicyFailed`: a policy's library refused a step; ends as a divergence does.
- :class:`BackendError`: the host world (SUMO) failed mid-run; the run ends ``error``.
- :func:`warn`: what a run goes on after, said as it happens.
"""

import sys


def warn(text: str) -> None:
    """A ``bridge: warning:`` line on stderr, flushed (a log sees it when it happens)."""
    print(f"bridge: warning: {text}", file=sys.stderr, flush=True)


class ConfigError(ValueError):
    """A configuration or usage error: reported as one line, exit status 2."""


def checked(build, origin: str):
    """``build()``, with any ConfigError (or a TypeError or ValueError a parser let
    through) re-raised as one ConfigError that names ``origin`` first.

    Args:
        build: a callable of no arguments, e.g. ``lambda: ModelConfig(**values)``.
        origin: where the values came from (``"--set eta"``, ``"spec: trial 3"``).
    """
    try:
        return build()
    except (ConfigError, TypeError, ValueError) as e:
        raise ConfigError(f"{origin}: {e}") from None


class ModelDiverged(RuntimeError):
    """The state turned NaN or infinite."""

    def __init__(self, step: int, particle: str, what: str) -> None:
        super().__init__(
            f"model diverged at step {step}: {what} of particle {particle} is not finite"
        )
        self.step, self.particle, self.what = step, particle, what


class PolicyFailed(ModelDiverged):
    """A policy's library refused a step (a run ends as diverged does, outputs kept)."""

    def __init__(self, step: int, policy: str, message: str) -> None:
        RuntimeError.__init__(self, f"policy {policy} failed at step {step}: {message}")
        self.step, self.particle, self.what = step, "", policy


class BackendError(RuntimeError):
    """The host world failed mid-run (e.g. SUMO); the run ends with status ``error``."""
