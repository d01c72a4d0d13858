"""covcli's kernels: plain Python functions that numba compiles once the work is worth it.

Every hot loop of covcli is a small function written in the subset of Python that numba compiles
(``@kernel`` instead of ``@numba.njit(cache=True)``). Importing numba and loading its cached
kernels costs about 0.4 s of a process's life (0.19 s to import, 0.2 s to set up its compiler on
the first kernel, a few ms per kernel after that), which is most of a small command: dividing
the arena at 0.5 m takes far less than that when the kernels simply run as Python. So:

- a process starts *interpreted*: a kernel called from Python runs as the Python function it is,
  and numba is not imported;
- each interpreted call adds the size of its largest array argument to a work count (a unit is
  about 4 us of interpreted kernel on the arena's divisions), and a caller that knows a large
  computation is coming says so (:func:`expect`); once the count passes
  :data:`WORK_BUDGET` the process turns *compiled* for good: numba is imported, and every kernel
  call from then on goes to its compiled (and disk-cached) version;
- a kernel calling another calls it the way it runs itself: compiled code calls the compiled one
  directly, an interpreted kernel the Python function (the switch happens between top-level
  calls only). Kernels take arrays and numbers, never Python lists: numba's typed lists
  cannot be cached, and compiling their methods cost a process 0.7 s.

The switch depends on the work counted, never on the clock, so a given input always takes the
same path. The two paths compute the same results (tests/test_jit.py runs whole stages both ways
on generated maps). ``COVCLI_JIT=compiled`` (always numba) or ``COVCLI_JIT=interpreted`` (never;
slow, for debugging) override the choice.
"""

from __future__ import annotations

import os
import threading

import numpy as np

#: Work after which a process compiles its kernels: about 0.3 s of interpreted kernels, a little
#: less than what numba costs to import and set up (measured on the arena, 2-core machine).
WORK_BUDGET = 75_000

_MODES = ("auto", "compiled", "interpreted")


class _State:
    """The process's mode and work count (one for all threads: a caller that runs kernels in
    threads decides first, with :func:`expect`, so that the switch never falls at a moment that
    depends on the threads' order)."""

    def __init__(self) -> None:
        mode = os.environ.get("COVCLI_JIT", "auto").strip().lower() or "auto"
        self.mode = mode if mode in _MODES else "auto"
        self.work = 0
        self.inside = 0  # interpreted kernels running (their own kernel calls stay interpreted)


_state = _State()
_numba = None
_lock = threading.Lock()


def _load_numba():
    """numba, imported once, taught that a :class:`Kernel` inside compiled code is its dispatcher."""
    global _numba
    with _lock:
        if _numba is None:
            import numba
            from numba.core import types
            from numba.extending import typeof_impl

            @typeof_impl.register(Kernel)
            def _typeof_kernel(val, c):
                return types.Dispatcher(val.compiled)

            _numba = numba
    return _numba


class Kernel:
    """A function numba can compile; call it like the function (see the module docstring)."""

    def __init__(self, py_func, options: dict):
        self.py_func = py_func
        self._options = options
        self._compiled = None
        self.__name__ = py_func.__name__
        self.__qualname__ = py_func.__qualname__
        self.__doc__ = py_func.__doc__
        self.__module__ = py_func.__module__
        self.__wrapped__ = py_func

    @property
    def targetoptions(self) -> dict:
        """The numba options (what a dispatcher calls its ``targetoptions``): numba's inliner
        looks for them on the global a compiled function calls, so a kernel marked
        ``inline="always"`` is inlined into the compiled kernels that call it (without this
        attribute it was a call, and a call with arrays costs reference counting each time)."""
        return self._options

    @property
    def compiled(self):
        """The numba dispatcher (made on first use, with the on-disk cache)."""
        if self._compiled is None:
            numba = _load_numba()
            self._compiled = numba.njit(cache=True, **self._options)(self.py_func)
        return self._compiled

    def __call__(self, *args):
        state = _state
        if state.inside:  # called by an interpreted kernel: interpreted too, never switched midway
            return self.py_func(*args)
        if state.mode == "auto":
            state.work += max([a.size for a in args if isinstance(a, np.ndarray)], default=1)
            if state.work > WORK_BUDGET:
                state.mode = "compiled"
        if state.mode != "compiled":
            state.inside += 1
            try:
                return self.py_func(*args)
            finally:
                state.inside -= 1
        return self.compiled(*args)

    def __repr__(self) -> str:
        return f"<covcli kernel {self.__module__}.{self.__qualname__}>"


def kernel(func=None, **options):
    """``@kernel`` or ``@kernel(nogil=True, ...)``: numba.njit's options, always with its cache."""
    if func is None:
        return lambda f: Kernel(f, options)
    return Kernel(func, options)


def expect(work: int) -> None:
    """Say that about ``work`` array elements of kernel work are coming (e.g. cells x iterations):
    a process that would pass :data:`WORK_BUDGET` with it compiles its kernels from now on."""
    state = _state
    if state.mode == "auto" and state.work + work > WORK_BUDGET:
        state.mode = "compiled"


def compiled() -> bool:
    """Whether kernel calls from Python go to numba now."""
    return _state.mode == "compiled"


class mode:
    """``with mode("compiled"):`` - a block in one mode (tests and benchmarks); the work count and
    mode of before are restored after."""

    def __init__(self, name: str):
        if name not in _MODES:
            raise ValueError(f"mode must be one of {_MODES}, got {name!r}")
        self.name = name

    def __enter__(self):
        self._saved = (_state.mode, _state.work)
        _state.mode, _state.work = self.name, 0
        return self

    def __exit__(self, *exc):
        _state.mode, _state.work = self._saved
        return False
