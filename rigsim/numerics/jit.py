"""How the 1 kHz kernels are compiled: one place for the numba options.

``kernel``: numba ``njit`` with ``cache=True`` and without numba's runtime (NRT). The kernels
never allocate; with NRT every array argument of a kernel that calls others or loops costs an
atomic incref/decref pair per call that numba cannot prune (measured: about 40 % of
``mass_and_forces``). ``helper``: the same, inlined into its callers so that it compiles the same
way. ``_nrt`` is a numba option without a public promise; if a numba release refuses it, the
kernels fall back to plain ``njit`` (correct, slower) and :data:`NRT_FREE` says so -- the
benchmarks print it, so a slowdown is never silent.

Rule: a kernel is called from Python or from another ``kernel``/``helper``, never from an
NRT-enabled ``njit`` function (mixing the two corrupts the heap: measured, malloc aborts).

Which to use (compile time against run time): numba inlines a ``helper`` at every call site by
deep-copying its IR twice and re-running its passes, nested helpers again at each level; LLVM
still inlines small ``kernel`` callees on its own. So a ``helper`` is for small, hot functions
and for those that return one array (a view: without NRT only an inlined function may);
anything of more than a few lines called from several places is a ``kernel``. Measured on this
machine (session 8, a cold cache, same hour): with the model's large functions and their view
tuples as helpers, 42 % of a cold compile was that copying, and rig, controller and lockstep
compiled in 445 s; as kernels in 242 s, at a cost of ~2.5 us in the controller's fused step
(19.5 -> 22 us, min of 30 batches) and ~1.5 us in the rig's period (29.7 -> 31). The inverse
model's three stage functions stayed helpers: as kernels they cost 7 us a step.
tests/rigsim/numerics/test_jit.py checks every compiled function of the kernel modules.

Numba's on-disk cache is keyed by each function's own source file only, so a cached kernel
would survive an edit of a kernel it calls in another file. :func:`configure_cache` points
``NUMBA_CACHE_DIR`` at a directory named by a hash of all kernel sources, which makes every
source change a fresh cache. It runs when this module is imported; if numba was imported
before, its configuration is reloaded so that the directory still takes effect.
"""

from __future__ import annotations

import hashlib
import os
import sys
import tempfile
from pathlib import Path

_ROOT = Path(__file__).resolve().parents[2]  # the folder holding rigsim/ and controller/
_KERNEL_PACKAGES = ("rigsim", "controller")


def configure_cache() -> Path | None:
    """Set NUMBA_CACHE_DIR to ``.numba_cache/<hash of the kernel sources>`` (unless set)."""
    if "NUMBA_CACHE_DIR" in os.environ:
        return None
    digest = hashlib.sha1()
    for pkg in _KERNEL_PACKAGES:
        for path in sorted((_ROOT / pkg).rglob("*.py")):  # every subpackage
            text = path.read_bytes()
            # only modules that compile kernels: editing a CLI or a test must not recompile all
            if b"@kernel" in text or b"@helper" in text or b"njit" in text:
                digest.update(path.relative_to(_ROOT).as_posix().encode())
                digest.update(text)
    for base in (_ROOT / ".numba_cache", Path(tempfile.gettempdir()) / "flexteleop-numba-cache"):
        target = base / digest.hexdigest()[:16]
        try:
            target.mkdir(parents=True, exist_ok=True)
        except OSError:
            continue
        if os.access(target, os.W_OK):
            os.environ["NUMBA_CACHE_DIR"] = str(target)
            if "numba" in sys.modules:  # numba read its environment at import: read it again
                sys.modules["numba"].core.config.reload_config()
            return target
    return None


def _make_decorators():
    import numba as nb

    # _nrt is a private numba option that numba's own type hints do not list
    try:
        probe = nb.njit(cache=False, _nrt=False)(lambda x: x + 1.0)  # type: ignore[call-overload]
        probe(1.0)
        return (
            nb.njit(cache=True, _nrt=False),  # type: ignore[call-overload]
            nb.njit(cache=True, _nrt=False, inline="always"),  # type: ignore[call-overload]
            True,
        )
    except Exception:  # noqa: BLE001 - any refusal of the private option means: fall back
        return nb.njit(cache=True), nb.njit(cache=True, inline="always"), False


configure_cache()  # before numba is imported: numba reads NUMBA_CACHE_DIR once, at import
kernel, helper, NRT_FREE = _make_decorators()
