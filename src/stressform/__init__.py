"""stressform: lighter 3D-printable parts that still carry the load.

The Python API (docs/api.md): ``load_problem``, ``analyze``, ``run``, ``verify``, ``field``,
``compare``, ``load_sweep``, ``sweep``; errors ``InputError`` (bad input, exit 2) and ``UnsolvableError`` (exit 3). The API's
modules load on first use, so ``import stressform`` stays light.
"""

__version__ = "0.1.0"

_API = ("load_problem", "analyze", "run", "verify", "field", "compare", "load_sweep", "sweep", "RunResult")
_ERRORS = ("InputError", "UnsolvableError", "StressformError")

__all__ = ["__version__", *_API, *_ERRORS]


def __getattr__(name):
    if name in _API:
        from . import api

        return getattr(api, name)
    if name in _ERRORS:
        from . import errors

        return getattr(errors, name)
    raise AttributeError(f"module 'stressform' has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(__all__))
