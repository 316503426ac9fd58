"""The numba toolkit of every compiled kernel in flexteleop (public; rigsim and controller use it).

- :mod:`~rigsim.numerics.jit`: the ``kernel`` and ``helper`` decorators (``cache=True``, no NRT)
  and the source-hashed numba cache directory;
- :mod:`~rigsim.numerics.flat`: flat preallocated buffers and their 2-D/3-D views;
- :mod:`~rigsim.numerics.linalg`: allocation-free LU, Householder QR and Cholesky for small
  systems;
- :mod:`~rigsim.numerics.rk4`: the classical RK4 stage arithmetic every integrator kernel uses.

Importing :mod:`~rigsim.numerics.jit` configures numba's cache before numba is imported (or
reloads numba's configuration if it already was).
"""
