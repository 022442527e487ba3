"""Semi-active and active control of the quarter car.

* :mod:`~mrsuspension.control.laws`: the controllers, symbolic laws with
  their parameters: system controllers (skyhook family, LQR) give a desired
  force, damper controllers (HSF, SFM, inverse) turn it into a command.
* :mod:`~mrsuspension.control.linear`: exact linearisation of the symbolic
  quarter car into a ``control.StateSpace``, and LQR design on it.
* :mod:`~mrsuspension.control.feedback`: the sampled-data closed loop as
  one CasADi graph (an integrator step per control period, repeated with
  ``mapaccum``).
* :mod:`~mrsuspension.control.mpc`: model predictive control on the linear
  car, a dense QP built once in CasADi (semi-active constraint), and the
  python-control baseline.
"""
