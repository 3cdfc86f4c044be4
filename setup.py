"""Builds bridge._aot, the kernels compiled ahead of time (see bridge/model/build.py).

Optional: where it cannot be built (no C compiler, say), the install goes on and the
kernels compile on their first call instead.
"""

import sys
import types
from pathlib import Path

from setuptools import Extension, setup
from setuptools.command.build_ext import build_ext


class BuildKernels(build_ext):
    def build_extension(self, ext):
        # bridge/__init__ imports the whole library (torch, pandas, SUMO), which the build
        # environment lacks; the kernels need only numpy and numba
        package = types.ModuleType("bridge")
        package.__path__ = [str(Path(__file__).resolve().parent / "bridge")]
        sys.modules["bridge"] = package
        try:
            from bridge.model import build as aot

            aot.build(Path(self.get_ext_fullpath(ext.name)).resolve())
        except Exception as e:  # the JIT path remains
            print(f"warning: kernels not compiled ahead of time ({e})", file=sys.stderr)


setup(ext_modules=[Extension("bridge._aot", sources=[])], cmdclass={"build_ext": BuildKernels})
