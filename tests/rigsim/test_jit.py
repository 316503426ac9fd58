"""Every compiled function of the kernel modules is NRT-free (see rigsim/_jit.py for why)."""

from __future__ import annotations

import importlib

import pytest
from numba.core.registry import CPUDispatcher

import rigsim._jit as jit

KERNEL_MODULES = [
    "rigsim._kernels",
    "rigsim._dynamics",
    "rigsim._flat",
    "rigsim._linalg",
    "rigsim.servo",
    "rigsim.benchmarks",
    "controller._inverse",
    "controller._rigid",
    "controller._avoid",
    "controller.braking",
    "controller.filters",
    "controller._pipeline",
    "controller._lockstep",
]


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
    assert jit.NRT_FREE, "numba refused _nrt=False: kernels run with NRT (slower); see rigsim/_jit.py"
