"""Independent references shared by the damper tests (plain numpy and scipy)."""

import math

import numpy as np
from scipy.integrate import solve_ivp

import mrsuspension as ms


def quarter_car_scipy(car, y0, t, rates, force):
    """The quarter car over the thesis bump with a damper given by its numpy law, by scipy.

    Thesis eq. 3.2 with the parallel ``C_b`` (on for MR dampers), ``d = z_b - z_w``::

        M_b z_b'' = -K_b d - F_MR
        M_w z_w'' =  K_b d + F_MR - K_w (z_w - z_r) - C_w (z_w' - z_r')
        F_MR      =  F + C_b d'

    over ``z_r = 0.05 sin(pi t / 0.5)`` for ``0 <= t <= 0.5`` s, 0 after (``ms.bump()``).
    State ``y = (z_b, z_b', z_w, z_w', damper states...)``; ``rates(d, d', s)`` and
    ``force(d, d', s)`` are the damper's state rates and force ``F``. The bump and the flat
    road after it are integrated separately, so LSODA never steps across the kink at 0.5 s.

    Returns ``(Y, F, rest)``: states and damper force on ``t``, and the right-hand side at
    ``y0`` on a road at rest (zero when ``y0`` is a static equilibrium).
    """
    mb, mw, kb, kw, cb, cw = (car.parameters[n].value for n in ("m_b", "m_w", "k_b", "k_w", "c_b", "c_w"))
    h, T = 0.05, 0.5

    def rhs(tt, y, on_bump):
        zb, vb, zw, vw = y[:4]
        s = y[4:]
        zr, vr = (h * math.sin(math.pi * tt / T), h * math.pi / T * math.cos(math.pi * tt / T)) if on_bump \
            else (0.0, 0.0)
        d, dv = zb - zw, vb - vw
        f_mr = force(d, dv, s) + cb * dv
        return [vb, (-kb * d - f_mr) / mb, vw, (kb * d + f_mr - kw * (zw - zr) - cw * (vw - vr)) / mw,
                *rates(d, dv, s)]

    rest = np.asarray(rhs(0.0, np.asarray(y0, dtype=float), False))
    # LSODA: as accurate as Radau here and ~20x faster (the problem is only mildly stiff)
    opts = dict(method="LSODA", rtol=1e-11, atol=1e-14)
    first = t[t < T]
    sol1 = solve_ivp(rhs, (0.0, T), y0, t_eval=np.r_[first, T], args=(True,), **opts)
    sol2 = solve_ivp(rhs, (T, t[-1]), sol1.y[:, -1], t_eval=t[t >= T], args=(False,), **opts)
    assert sol1.success and sol2.success, (sol1.message, sol2.message)
    Y = np.hstack([sol1.y[:, :-1], sol2.y])
    F = np.array([force(y[0] - y[2], y[1] - y[3], y[4:]) for y in Y.T])
    return Y, F, rest


def library_and_scipy_over_bump(car, damper, command, rates, force):
    """The library's quarter car over ``ms.bump()`` (1.5 s, 1 ms, rtol 1e-9) and
    :func:`quarter_car_scipy` from the library's equilibrium, on the same grid.

    Returns ``(res, Y, F, rest, eq)``: the library result, the reference states and
    damper force, the reference right-hand side at the start on a road at rest,
    and the library's equilibrium states.
    """
    qcar = ms.QuarterCarModel(car, damper, ms.bump())
    res = ms.simulate(qcar, duration=1.5, dt=1e-3, command=command, rtol=1e-9, atol=1e-12)
    eq = qcar.equilibrium(command)["states"]
    assert list(eq) == list(res.states)
    Y, F, rest = quarter_car_scipy(car, [eq[n] for n in res.states], res.t, rates, force)
    return res, Y, F, rest, eq


def _spencer_parts(damper):
    """Spencer's modified Bouc-Wen damper (Spencer et al. 1997, eq. 3.18-3.19 of the
    thesis) in plain numpy, with the package's smoothing of ``|q'|`` (``tanh`` at the
    damper's ``smoothing``) and of ``|z|`` (``sqrt(z^2 + eps_z^2)``, ``eps_z`` 1e-6
    of the z bound). Returns ``force(d, dv, s, uf)`` and ``rates(d, dv, s, u)``
    with ``s = (z, y, u_filtered)``."""
    p = damper.parameters.valuesdict()
    eps = damper.smoothing
    eps_z = 1e-6 * (p["A"] / (p["beta"] + p["gamma"])) ** (1.0 / p["n"])
    f0 = p.get("f0", 0.0)

    def ydot_of(d, dv, z, y, uf):
        alpha, c0, c1 = p["alpha_a"] + p["alpha_b"] * uf, p["c0a"] + p["c0b"] * uf, p["c1a"] + p["c1b"] * uf
        return (alpha * z + c0 * dv + p["k0"] * (d - y)) / (c0 + c1), c1

    def force(d, dv, s, uf):
        ydot, c1 = ydot_of(d, dv, s[0], s[1], uf)
        return c1 * ydot + p["k1"] * (d - p["x0"]) + f0

    def rates(d, dv, s, u):
        z, y, uf = s
        ydot, _ = ydot_of(d, dv, z, y, uf)
        q = dv - ydot
        az = math.sqrt(z * z + eps_z * eps_z)
        zdot = (-p["gamma"] * q * math.tanh(q / eps) * az ** (p["n"] - 1) * z - p["beta"] * q * az ** p["n"]
                + p["A"] * q)
        return [zdot, ydot, -p["eta"] * (uf - u)]
    return force, rates


def closed_loop_scipy(car, damper, name, road, duration, y0, *, period=1e-3, parallel_damping=None,
                      gain=None, rtol=1e-10, atol=1e-13):
    """A sampled-data closed loop written again from the equations, integrated by
    scipy one control period at a time (LSODA to ``rtol``/``atol``), with zero-order
    hold: the reference the library's loop is checked against.

    Plant: thesis eq. 3.2 (the MR damper's force ``F`` plus the car's ``C_b d'``
    when ``parallel_damping``, else ``F`` alone; body ``-K_b d - F_s``, wheel
    ``K_b d + F_s + K_w (z_r - z_w) + C_w (z_r' - z_w')``). ``damper``: Spencer's
    model, or ``None`` for the ideal semi-active device of the ``+ideal`` layer
    (``F = max(u, 0) clip(v / eps, 0, 1) + min(u, 0) clip(-v / eps, 0, 1)``,
    ``eps`` 1 mm/s, Karnopp's device with the package's ramp). ``name``: one of
    ``passive``, ``mr-constant`` (0 V), ``SYSTEM+LAYER`` with SYSTEM skyhook,
    groundhook, hybrid, modified-skyhook or lqr (clipped; ``gain`` its 4 gains) and
    LAYER hsf, sfm (V_max the damper's top command, K = 1, N = 6), inverse or ideal,
    each with the thesis's defaults (c = 5000 N s/m, alpha = 0.5). ``y0``: the
    starting equilibrium ``(z_b, v_b, z_w, v_w, z, y, u_filtered)`` (the ideal
    device: the first four).

    Returns ``(Y, commands)``: the states on the ``n + 1`` samples and the command
    held over each period.
    """
    c = car.parameters.valuesdict()
    parallel = car.parallel_damping if parallel_damping is None else parallel_damping
    system, _, layer = name.partition("+")
    if name == "passive":
        cb_on, spencer, ideal = True, False, False
    else:
        cb_on, spencer, ideal = parallel, layer != "ideal", layer == "ideal"
    if spencer:
        force_of, rates_of = _spencer_parts(damper)
        lo, hi = damper.command.min, damper.command.max

    def device(y, u):
        d, dv = y[0] - y[2], y[1] - y[3]
        if spencer:
            return force_of(d, dv, y[4:], y[6])
        if ideal:
            eps = 1e-3
            return max(u, 0.0) * min(max(dv / eps, 0.0), 1.0) + min(u, 0.0) * min(max(-dv / eps, 0.0), 1.0)
        return 0.0

    def rhs(t, y, u):
        zr, vr = (float(v) for v in road(t))
        d, dv = y[0] - y[2], y[1] - y[3]
        fs = device(y, u) + (c["c_b"] * dv if cb_on else 0.0)
        out = [y[1], (-c["k_b"] * d - fs) / c["m_b"], y[3],
               (c["k_b"] * d + fs + c["k_w"] * (zr - y[2]) + c["c_w"] * (vr - y[3])) / c["m_w"]]
        return out + (rates_of(d, dv, y[4:], u) if spencer else [])

    def desired(y, zr, rest):
        vb, vw = y[1], y[3]
        if system == "skyhook":
            return 5000.0 * vb
        if system == "groundhook":
            return -5000.0 * vw
        if system == "hybrid":
            return 5000.0 * (0.5 * vb - 0.5 * vw)
        if system == "modified-skyhook":
            return 5000.0 * (0.5 * vb + 0.5 * (vb - vw))
        if system == "lqr":
            q = np.array([y[0] - y[2], vb, y[2] - zr, vw]) - rest
            f = -float(np.dot(gain, q))
            return f if f * (vb - vw) >= 0 else 0.0
        raise ValueError(f"no reference law for {name!r}")

    n = int(round(duration / period))
    y = np.array(y0, dtype=float)
    rest = np.array([y[0] - y[2], y[1], y[2] - float(road(0.0)[0]), y[3]])
    u = lo if spencer else 0.0  # held before the first sample
    f_prev = device(y, u)
    ys, us = [y], []
    for k in range(n):
        t = k * period
        zr = float(road(t)[0])
        if name in ("passive", "mr-constant"):
            u = 0.0
        else:
            f_d = desired(y, zr, rest)
            f = device(y, u)  # the force sensor, under the command held until now
            if layer == "ideal":
                u = f_d
            elif layer == "hsf":
                u = hi if (f_d - f) * f > 0 else lo
            elif layer == "sfm":
                total = sum(np.sign((f_d - (1 + j) * f) * f) + 1 for j in range(6))
                u = 0.0 if (total >= 11.5 and f * (f - f_prev) / period <= 0) else hi * total / 12
                f_prev = f
            elif layer == "inverse":
                d, dv = y[0] - y[2], y[1] - y[3]
                f_lo, f_hi = force_of(d, dv, y[4:], lo), force_of(d, dv, y[4:], hi)
                share = (f_d - f_lo) / (f_hi - f_lo) if abs(f_hi - f_lo) > 1e-9 else 0.0
                u = lo + min(max(share, 0.0), 1.0) * (hi - lo)
            else:
                raise ValueError(f"no reference layer for {name!r}")
        sol = solve_ivp(rhs, (t, t + period), y, args=(u,), method="LSODA", rtol=rtol, atol=atol)
        assert sol.success, sol.message
        y = sol.y[:, -1]
        ys.append(y)
        us.append(u)
    return np.array(ys).T, np.array(us)
