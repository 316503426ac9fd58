"""The numba toolkit of every compiled kernel in flexteleop (public; rigsim and controller use it).

- :mod:`~rigsim.numerics.jit`: the ``kernel`` and ``helper`` decorators (``cache=True``, no NRT)
  and the source-hashed numba cache directory;
- :mod:`~rigsim.numerics.flat`: flat preallocated buffers and their 2-D/3-D views;
- :mod:`~rigsim.numerics.linalg`: allocation-free LU and Householder QR for small systems.

Importing :mod:`~rigsim.numerics.jit` configures numba's cache before numba is imported (or
reloads numba's configuration if it already was).
"""
