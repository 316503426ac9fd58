"""The control algorithms of the 1 kHz path (the paper's method).

Per period, in :class:`~controller.control.pipeline.Pipeline` (one fused compiled kernel,
:mod:`~controller.control._pipeline`): operator filter, actuator-limit braking (eq. 1,
:mod:`~controller.control.braking`), adapted-pivot avoidance (eqs. 3-14,
:mod:`~controller.control.avoidance`), the desired-output filter
(:mod:`~controller.control.filters`), then the flexible inversion (servo constraints, redefined
output, RK4; :mod:`~controller.control.inversion`) or the rigid one. Also the zero dynamics of
the inverse model (:mod:`~controller.control.zero_dynamics`), used live to check redefinition
weights. No bus, no clock, no process here: the runtime and the offline tools drive these.
"""
