"""The sonarhil command line (thin: parses arguments, wires the packages together).

``sonarhil.__version__`` is looked up when first asked for (PEP 562): importlib.metadata
costs about 20 ms of every start and only ``--version`` needs it."""

from __future__ import annotations

import functools


@functools.cache
def version() -> str:
    """pyproject.toml's [project] version, once installed; ``0+unknown`` from a source tree
    that was never installed."""
    from importlib.metadata import PackageNotFoundError
    from importlib.metadata import version as installed

    try:
        return installed("sonarhil")
    except PackageNotFoundError:
        return "0+unknown"


def __getattr__(name: str) -> str:
    if name == "__version__":
        return version()
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
