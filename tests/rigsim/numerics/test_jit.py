"""Every compiled function of the kernel modules is NRT-free (see rigsim/numerics/jit.py for why)."""

from __future__ import annotations

import importlib
from pathlib import Path

import pytest
from numba.core.registry import CPUDispatcher

import rigsim.numerics.jit as jit

ROOT = Path(jit.__file__).resolve().parents[2]


def _kernel_modules() -> list[str]:
    """Every module below rigsim/ and controller/ that compiles a function (found, not listed:
    a new kernel module cannot be forgotten here)."""
    names = []
    for pkg in ("rigsim", "controller"):
        for path in sorted((ROOT / pkg).rglob("*.py")):
            text = path.read_text()
            if "@kernel" in text or "@helper" in text or "nb.njit" in text:
                names.append(".".join(path.relative_to(ROOT).with_suffix("").parts))
    return names


KERNEL_MODULES = [m for m in _kernel_modules() if m != "rigsim.numerics.jit"]


def test_the_kernel_modules_are_found():
    for m in (
        "rigsim.kernels",
        "rigsim.dynamics",
        "rigsim.rig_period",
        "rigsim.numerics.rk4",
        "controller.control._inverse",
        "controller.control._inverse_model",
        "controller.offline._lockstep",
    ):
        assert m in KERNEL_MODULES, KERNEL_MODULES


@pytest.mark.parametrize("name", KERNEL_MODULES)
def test_compiled_functions_use_the_project_decorators(name):
    module = importlib.import_module(name)
    dispatchers = [
        obj for obj in vars(module).values() if isinstance(obj, CPUDispatcher) and obj.py_func.__module__ == name
    ]
    assert dispatchers, f"{name} defines no compiled function"
    for d in dispatchers:
        assert type(d._cache).__name__ != "NullCache", f"{name}.{d.py_func.__name__} is not cached"
        if jit.NRT_FREE:
            assert d.targetoptions.get("_nrt") is False, f"{name}.{d.py_func.__name__} is compiled with NRT"


def test_the_private_numba_option_is_accepted():
    assert jit.NRT_FREE, "numba refused _nrt=False: kernels run with NRT (slower); see rigsim/numerics/jit.py"
