"""Realistic sensors and a steady-state Kalman filter inside the closed loop.

A production semi-active car does not measure the body's or the wheel's
velocity. It has accelerometers on the body and on the wheel, a ride-height
(suspension deflection) sensor and, for the MR controllers here, the force
of the damper. This module gives

* :class:`Sensor`: one of those sensors: white noise (seeded), a constant
  bias and a bandwidth (a first-order low-pass filter), simulated inside the
  controller's graph at each control sample;
* :func:`kalman`: a steady-state Kalman filter of the linear quarter car
  (designed with python-control's Riccati solver, at the control period)
  that estimates the car's states from those sensors, with the measured
  damper force as its known input and the road velocity as its unmeasured
  disturbance;
* :func:`estimated`: any controller reading the filter's estimates instead
  of the model's true states: a :class:`~mrsuspension.control.laws.Controller`
  whose law is sensors, filter and the original law in one symbolic
  function, so the closed loop stays one compiled CasADi graph with exact
  derivatives (tuning works through it, :func:`~mrsuspension.tune`).

``compare`` runs it by name: ``'skyhook+sfm+kalman'`` is ``skyhook+sfm``
reading the estimates of the :data:`PRODUCTION` sensors
(:func:`~mrsuspension.control.comparison.with_estimated` adds such a row after each
MR controller).

The cost of estimation, measured on the default scenario (passenger car,
its MR damper, five seeds of 10 s of ISO 8608 class C at 20 m/s; the
filter designed for that road; the production sensors, offsets included):
each MR controller on the model's states and on the filter's estimates,
the means over the seeds and the change, paired by seed, with its 95 %
interval::

    controller                 Wk accel. [m/s^2]      travel rms [mm]        tyre load ratio
                               true   est.  change    true   est.  change    true    est.    change
    skyhook+sfm                0.775  0.781 +0.7±0.5% 11.78  11.87 +0.7±0.6% 0.2462  0.2463  +0.0±0.4%
    modified-skyhook+sfm       0.925  0.937 +1.2±0.1% 10.46  10.54 +0.8±0.6% 0.2027  0.2019  -0.4±0.1%
    groundhook+hsf             1.479  1.494 +1.0±0.4% 11.84  11.27 -4.8±2.3% 0.2064  0.2065  +0.0±0.5%
    hybrid+sfm                 0.964  0.971 +0.8±0.1% 12.19  12.21 +0.1±0.3% 0.2073  0.2067  -0.3±0.1%
    lqr+sfm                    0.781  0.787 +0.7±0.6% 12.53  12.63 +0.7±0.9% 0.2431  0.2425  -0.3±0.3%
    modified-skyhook+inverse   1.235  1.271 +2.9±0.3%  7.49   7.69 +2.6±2.2% 0.1799  0.1816  +1.0±0.3%
    mpc+sfm                    0.781  0.786 +0.6±0.6% 12.56  12.64 +0.6±0.8% 0.2434  0.2427  -0.3±0.2%

Estimation costs 0.6-1.2 % of comfort with SFM and HSF, 2.9 % with the
inverse controller (whose damper model still reads the true internal
states: only its system law's inputs are estimated); travel and tyre load
move by less than their intervals or by under 1 %, but groundhook+hsf's
travel (-4.8 %). The filter's errors in the loop (skyhook+sfm, seeds 1 and
2), after the first 3 s (the start, where the road already moves and the
offsets are learned): 0.98 to 1.42 times its own standard deviations for
the deflections and the velocities (``sqrt(diag(P_filtered))``: 0.12 mm,
10 mm/s body, 0.18 mm tyre, 14 mm/s wheel), its model's road being white
where the ISO road is a sum of 564 waves. :func:`replay` gives a run's
estimates.

Timing at sample ``k``: each sensor filters the true signal sampled at
``t_k``, adds its bias and noise; the filter updates its prediction with
these readings (the current estimate ``x_k|k``, which the law reads), and
predicts ``x_k+1|k`` with the damper force measured at ``t_k`` held over
the period.

What is not modelled: the sensor's filter acts on the sampled signal (a
discrete filter with the continuous filter's pole, ``exp(-2 pi f_c T)``),
so the content above half the sample rate is not aliased as a real
sensor's would be; the force sensor's reading is the filter's input as if
it were the force (its bias and bandwidth, if given, are errors the filter
does not know of). The motion sensors' offsets are states of the filter
(random walks it learns over a few seconds, :data:`OFFSET_TIME`), started
at zero: the value of each sensor's bias is not told to it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import casadi as ca
import numpy as np

from ..checks import BadInput, BadType, is_number, positive_integer, positive_number
from ..model.parameters import Parameter
from ..roads import ISO8608_CLASSES, ISO8608_N0
from ..model.vehicle import QuarterCar
from .feedback import DEFAULT_PERIOD
from .laws import MEASUREMENTS, Controller

__all__ = ["Sensor", "SENSED", "PRODUCTION", "sensor_set", "road_velocity_intensity", "road_velocity_rms",
           "KalmanDesign", "kalman", "EstimatedController", "estimated", "replay", "sensing_function",
           "noise_function", "HEAVE_DRIFT", "ROAD_CORNER", "OFFSET_TIME", "ESTIMATED_SUFFIX", "CAR_STATES"]

#: What the sensors can measure (names of the loop's measurements).
SENSED = ("body_acceleration", "wheel_acceleration", "suspension_deflection", "damper_force")

#: The filter's car states, deviations from the run's rest: the LQR's
#: relative coordinates ``(z_b - z_w, z_b', z_w - z_r, z_w')`` [m, m/s, m,
#: m/s], and the road's height ``z_r`` [m].
CAR_STATES = ("suspension_deflection", "body_velocity", "tyre_deflection", "wheel_velocity", "road_displacement")

#: Spatial frequency [cycles/m] below which the filter's road stops
#: rising as ISO 8608's ``n^-2``: the lower edge of the band the library's
#: ISO roads are made of (see :func:`kalman`). It makes the road's height,
#: and so the car's absolute heave, a stationary quantity the filter can pin
#: down; as a random walk (no corner) the sensors' offsets could not be told
#: from a hill.
ROAD_CORNER = 0.011

#: Time [s] over which the filter lets each motion sensor's offset wander
#: by the sensor's noise level (a random walk; see :func:`kalman`): it learns
#: the offsets over a few seconds. On ISO C (skyhook+sfm, seeds 1 and 2,
#: 10 s) the estimated rows' Wk acceleration is within 0.3-0.4 % of the true
#: states' at 10 s, 0.5-0.9 % at 1 s, 0.1-0.3 % at 100 s; without offset
#: states, +8.3 % (the offsets unknown to the filter).
OFFSET_TIME = 10.0

#: The name suffix :func:`~mrsuspension.control.comparison.compare` reads as "with
#: estimated states": ``'skyhook+sfm+kalman'``.
ESTIMATED_SUFFIX = "+kalman"

#: Intensity [m^2/s^3] of a white acceleration the filter may assume on
#: the car's heave (both masses alike), besides the road: 0, none. A
#: constant accelerometer offset looks like a hill (a constant road velocity
#: lifts the whole car at a constant rate); before the filter's road had its
#: corner (:data:`ROAD_CORNER`) and the offsets were states, its slowest pole
#: was at 30 s and the default sensors' offsets became a 1.2 m/s error of
#: the body velocity, and this term was the cure a production skyhook's
#: high-pass filter is; it also discards the car's true heave on the road's
#: longest waves (skyhook+sfm +15 % Wk at 1e-3, seed 1 of ISO C). Kept for
#: filters designed without offset states.
HEAVE_DRIFT = 0.0

#: Largest sensor seed: the generator's seeding arithmetic is exact below it.
MAX_SENSOR_SEED = 2 ** 31 - 1


@dataclass(frozen=True)
class Sensor:
    """One sensor: ``y_k = f_k + bias + noise * n_k``.

    ``f_k = a f_{k-1} + (1 - a) s(t_k)`` is the true signal ``s`` through
    a first-order low-pass filter of the given bandwidth, discretised with
    its pole at the control period ``T`` (``a = exp(-2 pi bandwidth T)``;
    ``a = 0``, no filter, for an infinite bandwidth); ``n_k`` are standard
    normal draws, independent between samples and sensors.

    Attributes
    ----------
    measurement : str
        One of :data:`SENSED`.
    noise : float
        Standard deviation of the white noise at each sample [the
        measurement's unit: m/s^2, m or N].
    bias : float
        Constant offset [the measurement's unit]; the filter estimates it
        (a motion sensor's) without being told its value.
    bandwidth : float
        Corner frequency of the sensor's first-order filter [Hz]; ``inf``
        (the default) for none.
    """

    measurement: str
    noise: float
    bias: float = 0.0
    bandwidth: float = math.inf

    def __post_init__(self):
        if not isinstance(self.measurement, str) or self.measurement not in SENSED:
            raise BadInput(f"sensor measurement must be one of {', '.join(SENSED)}, got {self.measurement!r}"[:300])
        unit = MEASUREMENTS[self.measurement][0]
        where = f"sensor {self.measurement!r}"
        if not is_number(self.noise) or not math.isfinite(self.noise) or self.noise < 0:
            raise BadInput(f"{where}: noise must be a standard deviation >= 0 in {unit}, got {self.noise!r}"[:300])
        if not is_number(self.bias) or not math.isfinite(self.bias):
            raise BadInput(f"{where}: bias must be a finite offset in {unit}, got {self.bias!r}"[:300])
        if not is_number(self.bandwidth) or math.isnan(self.bandwidth) or self.bandwidth <= 0:
            raise BadInput(f"{where}: bandwidth must be a corner frequency > 0 in Hz (inf for none), got "
                           f"{self.bandwidth!r}"[:300])
        object.__setattr__(self, "noise", float(self.noise))
        object.__setattr__(self, "bias", float(self.bias))
        object.__setattr__(self, "bandwidth", float(self.bandwidth))

    def pole(self, period: float) -> float:
        """The discrete filter's pole ``a`` at the control period [s]."""
        return 0.0 if math.isinf(self.bandwidth) else math.exp(-2 * math.pi * self.bandwidth * period)


#: The sensors of a production semi-active car (typical data-sheet values):
#:
#: * body: a MEMS accelerometer of the ride-control kind, 0.02 m/s^2
#:   (2 mg) of noise in its 100 Hz band, a residual offset of 0.05 m/s^2
#:   after calibration;
#: * wheel: a wider-range (±50 g) accelerometer on the knuckle, 0.2 m/s^2,
#:   offset 0.2 m/s^2, 200 Hz;
#: * ride height: a rotary Hall sensor through its linkage, 0.2 mm of
#:   noise, 0.5 mm offset, 100 Hz;
#: * damper force: a load cell in series with the MR damper, 20 N (what
#:   the nonlinear MPC's filter assumes), no offset, its band far above the
#:   loop's.
PRODUCTION = (Sensor("body_acceleration", 0.02, 0.05, 100.0),
              Sensor("wheel_acceleration", 0.2, 0.2, 200.0),
              Sensor("suspension_deflection", 2e-4, 5e-4, 100.0),
              Sensor("damper_force", 20.0))


def sensor_set(spec=None) -> tuple[Sensor, ...]:
    """A checked set of sensors, in :data:`SENSED` order.

    Parameters
    ----------
    spec : None, sequence of Sensor, or dict
        ``None``: :data:`PRODUCTION`. A sequence of :class:`Sensor`. Or a
        dict by measurement, each a :class:`Sensor` or a dict of its
        fields, ``{'body_acceleration': {'noise': 0.05, 'bandwidth': 50},
        ...}``. The damper force must be among them (the filter's input).

    Raises
    ------
    ValueError
        An unknown measurement, a repeated one, a bad field, or no force
        sensor; the message names it.
    """
    if spec is None:
        return PRODUCTION
    if isinstance(spec, dict):
        out = []
        for name, v in spec.items():
            if isinstance(v, Sensor):
                if v.measurement != name:
                    raise BadInput(f"sensors[{name!r}] is a sensor of {v.measurement!r}")
                out.append(v)
            elif isinstance(v, dict):
                unknown = set(v) - {"noise", "bias", "bandwidth"}
                if unknown or "noise" not in v:
                    raise BadInput(f"sensors[{name!r}] must be a dict with 'noise' (and optionally 'bias', "
                                   f"'bandwidth'), got keys {sorted(map(str, v))}"[:300])
                out.append(Sensor(name, **v))
            else:
                raise BadType(f"sensors[{name!r}] must be a Sensor or a dict such as {{'noise': 0.02, 'bias': 0.0, "
                              f"'bandwidth': 100.0}}, got {type(v).__name__}")
        spec = out
    if isinstance(spec, (str, bytes)) or not hasattr(spec, "__iter__"):
        raise BadType(f"sensors must be None, a list of Sensor or a dict by measurement, got "
                      f"{type(spec).__name__}")
    spec = list(spec)
    if not all(isinstance(s, Sensor) for s in spec):
        raise BadType("sensors must be Sensor objects, e.g. Sensor('body_acceleration', noise=0.02)")
    names = [s.measurement for s in spec]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise BadInput(f"sensors: {', '.join(dup)} given more than once")
    if "damper_force" not in names:
        raise BadInput("sensors: the damper force sensor is needed: the filter takes the measured damper force "
                       "as its input (and the MR damper laws read it); add Sensor('damper_force', noise=20.0)")
    if len(names) < 2:
        raise BadInput("sensors: give at least one motion sensor besides the damper force (body_acceleration, "
                       "wheel_acceleration, suspension_deflection)")
    return tuple(sorted(spec, key=lambda s: SENSED.index(s.measurement)))


# -- the road as process noise ---------------------------------------------------

def _iso_class(road_class) -> str:
    cls = str(road_class).upper()
    if cls not in ISO8608_CLASSES:
        raise BadInput(f"road_class must be an ISO 8608 class 'A' to 'H', got {road_class!r}"[:200])
    return cls


def road_velocity_intensity(road_class: str = "C", speed: float = 20.0) -> float:
    """Intensity ``q`` [m^2/s] of the road velocity as white noise,
    ``E[z_r'(t) z_r'(s)] = q delta(t - s)``.

    ISO 8608's displacement spectrum falls as the square of the spatial
    frequency, ``Gd(n) = Gd(n0) (n / n0)^-2``, so the road's *velocity*
    has a flat spectrum: at speed ``V`` its one-sided PSD is
    ``(2 pi f)^2 Gd(f / V) / V = 4 pi^2 Gd(n0) n0^2 V`` at every temporal
    frequency of the band (up to ``n_max V``, 57 Hz at 20 m/s, above the
    wheel hop). White process noise is then the road's own statistics, not
    an approximation of convenience; ``q`` is half that one-sided PSD:
    ``2 pi^2 Gd(n0) n0^2 V`` (1.01e-3 m^2/s for class C at 20 m/s).
    """
    cls = _iso_class(road_class)
    v = positive_number("speed", speed, "m/s")
    return 2 * math.pi ** 2 * ISO8608_CLASSES[cls] * ISO8608_N0 ** 2 * v


def road_velocity_rms(road_class: str = "C", speed: float = 20.0, n_min: float = 0.011,
                      n_max: float = 2.83) -> float:
    """RMS road velocity [m/s] over ISO 8608's band ``[n_min, n_max]``
    [cycles/m] at ``speed``: ``2 pi n0 V sqrt(Gd(n0) (n_max - n_min))``
    (0.338 m/s for class C at 20 m/s)."""
    cls = _iso_class(road_class)
    v = positive_number("speed", speed, "m/s")
    return 2 * math.pi * ISO8608_N0 * v * math.sqrt(ISO8608_CLASSES[cls] * (n_max - n_min))


# -- the filter's design ---------------------------------------------------------

@dataclass(frozen=True, eq=False)
class KalmanDesign:
    """A steady-state Kalman filter of the sampled quarter car (from :func:`kalman`).

    The filter's model, at the control period ``T``, for the state
    ``xi_k = (q_k, b_k, f_{k-1})`` (``q`` the car's :data:`CAR_STATES`,
    deviations from rest; ``b`` the motion sensors' offsets; ``f`` the
    previous outputs of the filtered motion sensors, deviations)::

        xi_k+1 = Phi xi_k + Gamma F_k + process noise   (covariance Q)
        y_k    = H xi_k   + J F_k     + sensor noise    (covariance R)

    with the cross-covariance ``S`` between the two (the force sensor's
    noise enters both, and the road velocity through the tyre's damping
    reaches the wheel's acceleration directly). ``F_k`` is the measured
    damper force, ``y_k`` the motion sensors' readings, both deviations.

    Attributes
    ----------
    sensors : tuple of Sensor
    channels : tuple of str
        The motion sensors, the order of ``y``.
    state_names : tuple of str
        :data:`CAR_STATES`, ``offset_<measurement>`` per motion sensor,
        then ``filter_<measurement>`` per filtered channel.
    Phi, Gamma, H, J, Q, R, S : ndarray
    L : ndarray
        Predictor gain, ``xi_k+1|k = Phi xi_k|k-1 + Gamma F_k + L e_k``
        (``e_k`` the innovation): ``(Phi P H' + S)(H P H' + R)^-1``.
    M : ndarray
        Update gain, ``xi_k|k = xi_k|k-1 + M e_k``: ``P H' (H P H' + R)^-1``.
    P : ndarray
        Steady-state covariance of the prediction error ``xi_k - xi_k|k-1``.
    P_filtered : ndarray
        Of the current estimate's error ``xi_k - xi_k|k``: ``P - M (H P H' + R) M'``.
    poles : ndarray
        Eigenvalues of ``Phi - L H`` (inside the unit circle).
    C, D_force : ndarray
        The motion sensors' true signals in the car's states and the force
        (continuous model): ``s = C q + D_force F`` (the estimates of the
        accelerations a law may read).
    period : float
        [s]
    road_intensity, road_rms : float
        ``q`` [m^2/s] of :func:`road_velocity_intensity` and the RMS road
        velocity [m/s] used for the tyre damping's direct term.
    noise_model : dict
        ``G``, ``J``, ``W``: the noises stacked as ``nu ~ N(0, W)`` (the
        car's process noise, the force sensor's, the road velocity's direct
        term, the sensors', the offsets' increments), entering ``xi_k+1``
        by ``G nu`` and ``y_k`` by ``J nu``: ``Q = G W G'``, ``R = J W J'``,
        ``S = G W J'``.
    """

    sensors: tuple
    channels: tuple
    state_names: tuple
    Phi: np.ndarray
    Gamma: np.ndarray
    H: np.ndarray
    J: np.ndarray
    Q: np.ndarray
    R: np.ndarray
    S: np.ndarray
    L: np.ndarray
    M: np.ndarray
    P: np.ndarray
    P_filtered: np.ndarray
    poles: np.ndarray
    C: np.ndarray
    D_force: np.ndarray
    period: float
    road_intensity: float
    road_rms: float
    noise_model: dict = field(default_factory=dict, repr=False)

    def step_function(self) -> ca.Function:
        """One sample of the filter: ``(xi_pred, y, F) -> (xi_now, xi_next)``,
        ``xi_now = xi_k|k`` and ``xi_next = xi_k+1|k`` (all deviations, SI)."""
        n, p = self.Phi.shape[0], self.H.shape[0]
        xi, y, f = ca.SX.sym("xi", n), ca.SX.sym("y", p), ca.SX.sym("F")
        e = y - ca.mtimes(ca.DM(self.H), xi) - ca.DM(self.J) * f
        now = xi + ca.mtimes(ca.DM(self.M), e)
        nxt = ca.mtimes(ca.DM(self.Phi), xi) + ca.DM(self.Gamma) * f + ca.mtimes(ca.DM(self.L), e)
        return ca.Function("kalman_step", [xi, y, f], [now, nxt], ["xi_pred", "y", "F"], ["xi_now", "xi_next"])


def _car_model(car: QuarterCar, parallel_damping, alpha: float):
    """Continuous model of the car with the damper force as an input, in
    :data:`CAR_STATES`: ``q' = A q + B F + G w``, and the sensed signals
    ``s = C q + D F + D_w w`` for :data:`SENSED` minus the force; the road
    ``z_r' = -alpha z_r + w``, ``w`` white."""
    from ..dampers import damper as make_damper
    from ..model.vehicle import QuarterCarModel
    from .linear import RELATIVE_TRANSFORM as T, ROAD_COLUMN, linearize
    pd = car.parallel_damping if parallel_damping is None else bool(parallel_damping)
    model = QuarterCarModel(car, make_damper("ideal-active"), parallel_damping=pd)
    outs = SENSED[:-1]
    absolute = linearize(model, 0.0, outputs=outs)
    A, B, C, D = (np.asarray(m, dtype=float) for m in (absolute.A, absolute.B, absolute.C, absolute.D))
    Ti = np.linalg.inv(T)
    Aq, Bq, Gq = T @ A @ Ti, T @ B[:, 0], T @ B[:, 2] - ROAD_COLUMN  # the road velocity's column
    A5 = np.zeros((5, 5))
    A5[:4, :4] = Aq
    A5[:4, 4] = -alpha * Gq
    A5[4, 4] = -alpha
    Cq, Dw = C @ Ti, D[:, 2]
    C5 = np.column_stack([Cq, -alpha * Dw])
    return A5, np.r_[Bq, 0.0], np.r_[Gq, 1.0], C5, D[:, 0], Dw


def _expm(a):
    from scipy.linalg import expm
    return expm(a)


def kalman(car: QuarterCar, sensors=None, *, period: float = DEFAULT_PERIOD, road_class: str = "C",
           speed: float = 20.0, parallel_damping: bool | None = None,
           heave_drift: float = HEAVE_DRIFT, road_corner: float = ROAD_CORNER,
           offset_time: float | None = OFFSET_TIME) -> KalmanDesign:
    """Design the steady-state Kalman filter of the sampled quarter car.

    The car is linear in its states and the damper force (the MR damper's
    nonlinearity is all in the force, which is measured), so the filter's
    model is exact but for the force held over a period. Its process noise
    is the road velocity, white with the intensity of
    :func:`road_velocity_intensity` (ISO 8608's velocity spectrum is flat:
    see there), which moves the road's height through a first-order corner
    at ``road_corner`` (the height is then stationary, as the band-limited
    ISO road is, so the car's absolute heave and the sensors' offsets can be
    told apart), discretised exactly (Van Loan); the tyre's damping passes
    the road velocity straight to the wheel's acceleration, where the
    white-noise idealisation would have infinite variance, so that term is
    taken with the band's RMS road velocity (:func:`road_velocity_rms`) and
    as white at the samples. The sensors' noise is the measurement noise;
    the force sensor's noise enters through the input; the motion sensors'
    offsets are random walks (``offset_time``). The gains come from
    python-control's discrete Riccati solver (``control.dare``, the
    solver of ``control.dlqe``, with the noises' cross-covariance, which
    ``dlqe`` does not take).

    Parameters
    ----------
    car : QuarterCar
    sensors : see :func:`sensor_set`
        Default :data:`PRODUCTION`.
    period : float
        Control period [s].
    road_class : str
        ISO 8608 class the filter is designed for (default ``'C'``).
    speed : float
        Vehicle speed [m/s] (default 20).
    parallel_damping : bool, optional
        Whether the MR damper acts beside the car's ``c_b`` (default the
        car's setting; as :func:`~mrsuspension.control.feedback.closed_loop`).
    heave_drift : float
        Intensity [m^2/s^3] of a white acceleration the filter assumes on
        the car's heave besides the road (default 0; :data:`HEAVE_DRIFT`
        says when it helps).
    road_corner : float
        Spatial frequency [cycles/m] of the road model's corner (default
        :data:`ROAD_CORNER`): the road's height is ``z_r' = -2 pi n_c V z_r
        + w``, ``w`` the white road velocity, whose spectrum is ISO 8608's
        ``n^-2`` above ``n_c`` and flat below.
    offset_time : float or None
        The motion sensors' offsets are random-walk states that wander by
        the sensor's noise level in this time [s] (default
        :data:`OFFSET_TIME`); ``None``: no offset states (the filter then
        takes the sensors as unbiased).

    Returns
    -------
    KalmanDesign
    """
    import control
    if not isinstance(car, QuarterCar):
        raise BadType(f"car must be a QuarterCar (mrsuspension.load_vehicle('passenger-car')), got "
                      f"{type(car).__name__}")
    if parallel_damping is not None and not isinstance(parallel_damping, (bool, np.bool_)):
        raise BadType(f"parallel_damping must be True, False or None, got {parallel_damping!r}"[:200])
    sens = sensor_set(sensors)
    T = positive_number("period", period, "s")
    q_road = road_velocity_intensity(road_class, speed)
    v_rms = road_velocity_rms(road_class, speed)
    v = positive_number("speed", speed, "m/s")
    alpha = 2 * math.pi * positive_number("road_corner", road_corner, "cycles/m") * v
    if offset_time is not None:
        offset_time = positive_number("offset_time", offset_time, "s")
    A, B, G, C_all, D_all, Dw_all = _car_model(car, parallel_damping, alpha)
    by = {s.measurement: s for s in sens}
    channels = tuple(n for n in SENSED[:-1] if n in by)
    rows = [SENSED.index(n) for n in channels]
    C, D, Dw = C_all[rows], D_all[rows], Dw_all[rows]
    a = np.array([by[n].pole(T) for n in channels])
    sigma = np.array([by[n].noise for n in channels])
    sigma_f = by["damper_force"].noise
    filt = [i for i, ai in enumerate(a) if ai > 0]
    nq, nf, p = len(CAR_STATES), len(filt), len(channels)
    n = nq + nf
    # the car over one period: force held (ZOH), road velocity white (Van Loan)
    zoh = _expm(np.block([[A, B[:, None]], [np.zeros((1, nq + 1))]]) * T)
    Ad, Bd = zoh[:nq, :nq], zoh[:nq, nq]
    vl = _expm(np.block([[-A, q_road * np.outer(G, G)], [np.zeros((nq, nq)), A.T]]) * T)
    Qd = vl[nq:, nq:].T @ vl[:nq, nq:]
    heave = 0.0 if is_number(heave_drift) and heave_drift == 0 else positive_number("heave_drift", heave_drift,
                                                                                       "m^2/s^3")
    gh = np.array([0.0, 1.0, 0.0, 1.0, 0.0])  # both masses accelerated alike: the car's heave
    vh = _expm(np.block([[-A, heave * np.outer(gh, gh)], [np.zeros((nq, nq)), A.T]]) * T)
    Qd = Qd + vh[nq:, nq:].T @ vh[:nq, nq:]
    Qd = 0.5 * (Qd + Qd.T)
    # xi = (car, the motion sensors' offsets, the filtered channels' last outputs):
    # f_k = a f_k-1 + (1 - a) s_k, s_k = C q_k + D F_k + Dw z_r'(t_k); y_k = a f_k-1 + ... + offset + noise
    nb = p if offset_time is not None else 0
    n = nq + nb + nf
    ib, i_f = nq, nq + nb
    Phi = np.zeros((n, n))
    Phi[:nq, :nq] = Ad
    Phi[ib:ib + nb, ib:ib + nb] = np.eye(nb)
    Gamma = np.zeros(n)
    Gamma[:nq] = Bd
    H = np.zeros((p, n))
    H[:, :nq] = (1 - a)[:, None] * C
    H[:, ib:ib + nb] = np.eye(p)[:, :nb]
    J = (1 - a) * D
    Jr = (1 - a) * Dw  # the road velocity's direct term, in the readings
    Gr = np.zeros(n)   # and in the filter states it passes through
    for j, i in enumerate(filt):
        Phi[i_f + j, :nq] = (1 - a[i]) * C[i]
        Phi[i_f + j, i_f + j] = a[i]
        Gamma[i_f + j] = (1 - a[i]) * D[i]
        Gr[i_f + j] = Jr[i]
        H[i, i_f + j] = a[i]
    # the noises, stacked: nu = (car's process noise, force sensor's noise e,
    # road velocity's direct term r, sensors' noise v, offsets' increments)
    # xi+ = ... + Gn nu, y = ... + Jn nu; the true force is the reading minus e
    Gn = np.zeros((n, nq + 2 + 2 * p))
    Jn = np.zeros((p, nq + 2 + 2 * p))
    Gn[:nq, :nq] = np.eye(nq)
    Gn[:, nq], Jn[:, nq] = -Gamma, -J
    Gn[:, nq + 1], Jn[:, nq + 1] = Gr, Jr
    Jn[:, nq + 2:nq + 2 + p] = np.eye(p)
    drift = sigma ** 2 * T / offset_time if nb else np.zeros(p)
    Gn[ib:ib + nb, nq + 2 + p:] = np.eye(p)[:nb]
    W = np.zeros((nq + 2 + 2 * p,) * 2)
    W[:nq, :nq] = Qd
    W[nq, nq], W[nq + 1, nq + 1] = sigma_f ** 2, v_rms ** 2
    W[nq + 2:nq + 2 + p, nq + 2:nq + 2 + p] = np.diag(sigma ** 2)
    W[nq + 2 + p:, nq + 2 + p:] = np.diag(drift)
    Q, R, S = Gn @ W @ Gn.T, Jn @ W @ Jn.T, Gn @ W @ Jn.T
    zero = [channels[i] for i in range(p) if not R[i, i] > 0]
    if zero:
        raise BadInput(f"sensors: the filter needs noise > 0 on every motion sensor (its measurement noise "
                       f"covariance must be positive definite); {', '.join(zero)} has none")
    P, poles, Gt = control.dare(Phi.T, H.T, Q, R, S)
    P = 0.5 * (np.asarray(P) + np.asarray(P).T)
    L = np.asarray(Gt).T
    Re = H @ P @ H.T + R
    M = np.linalg.solve(Re, H @ P).T
    Pf = P - M @ Re @ M.T
    names = (CAR_STATES + tuple(f"offset_{c}" for c in channels[:nb])
             + tuple(f"filter_{channels[i]}" for i in filt))
    return KalmanDesign(sens, channels, names, Phi, Gamma, H, J, Q, R, S, L, M, P, 0.5 * (Pf + Pf.T),
                        np.asarray(poles), C, D, T, q_road, v_rms, {"G": Gn, "J": Jn, "W": W})


# -- the sensors' noise inside the graph -------------------------------------------

# MRG32k3a (L'Ecuyer 1999): a combined multiple recursive generator designed
# for double-precision arithmetic (every product below 2^53), so its
# sequence is exact in the compiled graph as in any reference implementation.
_M1, _M2 = 4294967087.0, 4294944443.0
_A12, _A13N, _A21, _A23N = 1403580.0, 810728.0, 527612.0, 1370589.0
_NORM = 1.0 / (_M1 + 1.0)
_WARM_UP = 16


def _mod(x, m):
    r = x - m * ca.floor(x / m)
    r = ca.if_else(r < 0, r + m, r)
    return ca.if_else(r >= m, r - m, r)


def _mrg_step(g):
    """``(state, uniform)``: one step of MRG32k3a on its six-number state."""
    p1 = _mod(_A12 * g[1] - _A13N * g[0], _M1)
    p2 = _mod(_A21 * g[5] - _A23N * g[3], _M2)
    u = ca.if_else(p1 > p2, (p1 - p2) * _NORM, (p1 - p2 + _M1) * _NORM)
    return ca.vertcat(g[1], g[2], p1, g[4], g[5], p2), u


def _mrg_seeded(seed):
    """The generator's state for an integer ``seed`` (0 .. 2^31 - 1), after
    a warm-up, so neighbouring seeds give unrelated sequences."""
    g = ca.vertcat(1 + _mod(seed * 69069.0 + 12345.0, _M1 - 1), 12345.0, 12345.0,
                   1 + _mod(seed * 1664525.0 + 1013904223.0, _M2 - 1), 12345.0, 12345.0)
    for _ in range(_WARM_UP):
        g, _u = _mrg_step(g)
    return g


def _normals(g, count: int):
    """``count`` standard normal draws (Box-Muller on pairs of uniforms) and the next state."""
    out = []
    while len(out) < count:
        g, u1 = _mrg_step(g)
        g, u2 = _mrg_step(g)
        r = ca.sqrt(-2 * ca.log(u1))
        out += [r * ca.cos(2 * math.pi * u2), r * ca.sin(2 * math.pi * u2)]
    return ca.vertcat(*out[:count]), g


def noise_function(count: int) -> ca.Function:
    """``(seed) -> (state)`` and ``(state) -> (normals, state_next)`` of the sensors' generator, as used in the loop."""
    s, g = ca.SX.sym("seed"), ca.SX.sym("g", 6)
    z, g_next = _normals(g, count)
    return (ca.Function("sensor_seed", [s], [_mrg_seeded(s)]),
            ca.Function("sensor_noise", [g], [z, g_next]))


def sensing_function(design: KalmanDesign, names, period: float) -> ca.Function:
    """One sample of the sensors and the filter: ``(m, f_prev, g, xi_pred,
    rest) -> (f, g_next, xi_now, xi_next, y)``: ``m`` the true signals of
    ``names`` (absolute), ``f`` the sensors' filters, ``g`` the noise
    generator's state, ``y`` the readings (absolute), ``xi`` the filter's
    state (deviations from ``rest``)."""
    sens = {s.measurement: s for s in design.sensors}
    ns = len(names)
    m, f_prev, g = ca.SX.sym("m", ns), ca.SX.sym("f", ns), ca.SX.sym("g", 6)
    xi, rest = ca.SX.sym("xi", design.Phi.shape[0]), ca.SX.sym("rest", ns)
    a = ca.DM([sens[n].pole(period) for n in names])
    bias = ca.DM([sens[n].bias for n in names])
    sigma = ca.DM([sens[n].noise for n in names])
    f = a * f_prev + (1 - a) * m
    z, g_next = _normals(g, ns)
    y = f + bias + sigma * z
    i_force = list(names).index("damper_force")
    y_dev = ca.vertcat(*[y[names.index(c)] - rest[names.index(c)] for c in design.channels])
    xi_now, xi_next = design.step_function()(xi, y_dev, y[i_force] - rest[i_force])
    return ca.Function("sense_and_filter", [m, f_prev, g, xi, rest], [f, g_next, xi_now, xi_next, y],
                       ["m", "f_prev", "g", "xi_pred", "rest"], ["f", "g_next", "xi_now", "xi_next", "y"])


def replay(result) -> dict:
    """The estimates an estimated controller's law computed in a run, and
    the true values: the same sensors, noise and filter replayed on the
    run's measurements (:attr:`~mrsuspension.control.feedback.ClosedLoopResult.measurements`).

    Returns
    -------
    dict
        ``'estimate'`` and ``'true'``: :data:`CAR_STATES` (deviations from
        the run's rest, SI) at the samples ``t_0 .. t_n-1``; ``'readings'``:
        the sensors' readings by measurement (absolute).
    """
    ctrl = result.controller
    if not isinstance(ctrl, EstimatedController):
        raise BadType(f"replay takes the result of a run of an estimated controller, got one of {ctrl.name}")
    design, names = ctrl.design, ctrl.needs
    source = {"damper_force": "mr_force"}
    n = len(result.t) - 1
    m = np.vstack([np.asarray(result[source.get(nm, nm)], dtype=float)[:n] for nm in names])
    rest = m[:, 0].copy()  # the run starts at rest
    seed_fn, _ = noise_function(len(names))
    sense = sensing_function(design, names, result.stats["period"])
    f, g = rest.copy(), np.asarray(seed_fn(ctrl.parameter_values()["sensor_seed"])).ravel()
    xi = np.zeros(design.Phi.shape[0])
    many = sense.mapaccum("replay", n, [1, 2, 3], [0, 1, 3])
    F, G, XI_NOW, XI, Y = many(m, f, g, xi, ca.repmat(ca.DM(rest), 1, n))
    est = np.asarray(XI_NOW)[:len(CAR_STATES)]
    ys = np.asarray(Y)
    st, sg = result.states, result.signals
    k = slice(0, n)
    d = np.asarray(sg["suspension_deflection"])[k]
    zt = np.asarray(st["z_w"])[k] - np.asarray(sg["road_displacement"])[k]
    zr = np.asarray(sg["road_displacement"])[k]
    true = np.vstack([d - d[0], np.asarray(st["v_b"])[k], zt - zt[0], np.asarray(st["v_w"])[k], zr - zr[0]])
    return {"estimate": dict(zip(CAR_STATES, est)), "true": dict(zip(CAR_STATES, true)),
            "readings": dict(zip(names, ys))}


# -- a controller on estimated states -----------------------------------------------

@dataclass(frozen=True)
class EstimatedController(Controller):
    """A controller whose law reads the Kalman filter's estimates (from :func:`estimated`).

    Its measurements (:attr:`needs`) are the sensors' true signals; its law
    simulates the sensors on them (filter, bias, seeded noise), runs the
    filter, and hands the wrapped law the estimates: the car's states and
    velocities, the accelerations the model gives for them, the suspension
    velocity, the tyre deflection, and the force sensor's reading as
    ``damper_force``. Its memory is the sensors' filters, the noise
    generator, the filter's prediction, then the wrapped law's memory. Its
    parameters are the wrapped law's and ``sensor_seed`` (fixed).

    Attributes
    ----------
    inner : Controller
        The wrapped controller.
    design : KalmanDesign
        The filter, with its sensors.
    """

    inner: Controller = field(default=None, repr=False)
    design: KalmanDesign = field(default=None, repr=False, compare=False)

    @property
    def name(self) -> str:
        return self.inner.name + ESTIMATED_SUFFIX

    @property
    def needs(self) -> tuple[str, ...]:
        want = {s.measurement for s in self.design.sensors}
        return tuple(n for n in MEASUREMENTS if n in want)

    @property
    def n_state(self) -> int:
        return len(self.design.sensors) + 6 + self.design.Phi.shape[0] + self.inner.n_state

    def with_values(self, **values) -> "EstimatedController":
        """The same controller with other parameter values (the wrapped law's too)."""
        new = super().with_values(**values)
        return replace(new, inner=replace(self.inner, parameters=new.parameters[:len(self.inner.parameters)]))

    def function(self, ctx, extra=()):
        inner, design = self.inner, self.design
        if abs(ctx.period - design.period) > 1e-12 * design.period:
            raise BadInput(f"{self.name}: the filter was designed for a period of {design.period:g} s, the loop "
                           f"runs at {ctx.period:g} s: design it with estimated(..., period={ctx.period:g})")
        sym = ca.MX if inner.system.symbolic == "MX" else ca.SX
        names = self.needs
        ns, nxi, ni = len(names), design.Phi.shape[0], len(inner.parameters)
        m, s, p = sym.sym("m", ns), sym.sym("s", self.n_state), sym.sym("theta", len(self.parameters))
        rest = [ctx.rest.get(n, 0.0) for n in names]
        # the inner law: estimates are deviations, so its rest is zero but the force's
        i_force = names.index("damper_force")
        inner_ctx = replace(ctx, rest={"damper_force": rest[i_force]})
        inner_step, inner_init = inner.function(inner_ctx, extra)
        sense = sensing_function(design, names, ctx.period)
        C, D = ca.DM(design.C), ca.DM(design.D_force)

        def inner_measurements(xi, y_force, f_dev):
            q = xi[:len(CAR_STATES)]
            sig = ca.mtimes(C, q) + D * f_dev  # the sensed signals the model gives for the estimate
            by = {"suspension_deflection": q[0], "body_velocity": q[1], "tyre_deflection": q[2],
                  "wheel_velocity": q[3], "suspension_velocity": q[1] - q[3], "damper_force": y_force}
            for k, c in enumerate(design.channels):
                if c != "suspension_deflection":
                    by[c] = sig[k]
            missing = [n for n in inner.needs if n not in by]
            if missing:
                raise BadInput(f"{self.name}: the filter does not estimate {', '.join(missing)}: add its sensor")
            return ca.vertcat(*[by[n] for n in inner.needs]) if inner.needs else sym(0, 1)

        f_prev, g = s[:ns], s[ns:ns + 6]
        xi = s[ns + 6:ns + 6 + nxi]
        s_inner = s[ns + 6 + nxi:]
        f, g_next, xi_now, xi_next, y = sense(m, f_prev, g, xi, ca.vertcat(*rest))
        f_dev = y[i_force] - rest[i_force]
        m_inner = inner_measurements(xi_now, y[i_force], f_dev)
        u, s_inner_next, f_d = inner_step(m_inner, s_inner, p[:ni], *extra)
        step = ca.Function("control_law", [m, s, p, *extra], [u, ca.vertcat(f, g_next, xi_next, s_inner_next), f_d],
                           ["m", "s", "p", *[f"extra{k}" for k in range(len(extra))]], ["command", "s_next", "f_d"])
        # at rest: the sensors' filters settled on the true signals, the filter on zero deviations
        xi0 = sym.zeros(nxi)
        m0_inner = inner_measurements(xi0, m[i_force], m[i_force] - rest[i_force])
        seed_fn, _ = noise_function(ns)
        s0 = ca.vertcat(m, seed_fn(p[ni]), xi0, inner_init(m0_inner, p[:ni], *extra))
        init = ca.Function("control_init", [m, p, *extra], [s0])
        return step, init


def estimated(controller: Controller, car: QuarterCar, sensors=None, *, period: float = DEFAULT_PERIOD,
              road_class: str = "C", speed: float = 20.0, parallel_damping: bool | None = None,
              seed: int = 0) -> EstimatedController:
    """``controller`` reading a Kalman filter's estimates instead of the model's states.

    Parameters
    ----------
    controller : Controller
        Any controller of :func:`~mrsuspension.control.laws.controller`
        (or :func:`~mrsuspension.control.comparison.controller_by_name`), for example
        ``controller('skyhook+sfm')``.
    car : QuarterCar
        The car the filter is designed on (the loop's car).
    sensors : see :func:`sensor_set`
        Default :data:`PRODUCTION`.
    period, road_class, speed, parallel_damping
        As for :func:`kalman`: the loop's period and the road the filter
        is designed for.
    seed : int
        Seed of the sensors' noise (0 .. 2^31 - 1); the controller's fixed
        parameter ``sensor_seed`` (``with_values(sensor_seed=...)``).

    Returns
    -------
    EstimatedController
        Named ``controller.name + '+kalman'``.

    Examples
    --------
    >>> import mrsuspension as ms
    >>> from mrsuspension.control.laws import controller
    >>> car = ms.load_vehicle("passenger-car")
    >>> c = estimated(controller("skyhook+sfm"), car)
    >>> c.name, c.needs
    ('skyhook+sfm+kalman', ('body_acceleration', 'wheel_acceleration', 'suspension_deflection', 'damper_force'))
    """
    from ..model.presets import as_vehicle  # a preset's name is read
    car = as_vehicle(car, "car")
    if not isinstance(controller, Controller):
        raise BadType(f"controller must be a Controller (controller('skyhook+sfm')), got {type(controller).__name__}")
    if isinstance(controller, EstimatedController):
        raise BadInput(f"{controller.name} already reads estimated states")
    if getattr(controller, "nmpc", None) is not None:
        raise BadInput(f"{controller.name}: the nonlinear MPC has its own filter (nmpc-ekf)")
    seed = positive_integer("seed", seed, 0)
    if seed > MAX_SENSOR_SEED:
        raise BadInput(f"seed must be an integer from 0 to {MAX_SENSOR_SEED}, got {seed}")
    design = kalman(car, sensors, period=period, road_class=road_class, speed=speed,
                    parallel_damping=parallel_damping)
    names = [q.name for q in controller.parameters]
    if "sensor_seed" in names:
        raise BadInput(f"{controller.name} has a parameter named sensor_seed already")
    seed_p = Parameter("sensor_seed", float(seed), "", min=0.0, max=float(MAX_SENSOR_SEED), fixed=True,
                       description="seed of the sensors' noise")
    return EstimatedController(controller.system, controller.damper, tuple(controller.parameters) + (seed_p,),
                               inner=controller, design=design)
