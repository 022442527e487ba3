"""What a fit returns (:class:`FitResult`: values, standard errors,
correlations, NRMSE per test, Ipopt's status, a report, a preset) and what a
prediction returns (:class:`Prediction`: a damper's force on measured
tests)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .data import DatasetError
from .solver import FitError
from ..checks import BadInput
from ..dampers import Damper


def nrmse(predicted, measured) -> float:
    """``100 rms(predicted - measured) / std(measured)`` [%]."""
    p, m = np.asarray(predicted, dtype=float), np.asarray(measured, dtype=float)
    return float(100.0 * np.sqrt(np.mean((p - m) ** 2)) / np.std(m))


def steady_and_ramps(dataset, predicted, keep) -> tuple[float | None, float | None]:
    """NRMSE [%] of ``predicted`` force over the compared samples (``keep``)
    of ``dataset`` inside its steady part (:attr:`Dataset.steady`) and
    outside it (the amplitude ramps, and any part cycle before the first
    steady reversal or after the last one).

    Both are scaled by the standard deviation of the measured force over
    all compared samples, as the test's :func:`nrmse` is, so that
    ``nrmse**2 == s * steady**2 + (1 - s) * ramps**2`` with ``s`` the share
    of the compared samples in the steady part: each says how much of the
    test's error the part carries, in the same unit. ``None`` for a part
    with no compared sample, both ``None`` for a test with no steady part
    (a random excitation, a stroke shorter than a cycle). From the force
    already predicted: no simulation.
    """
    span = dataset.steady
    if span is None:
        return None, None
    predicted, keep = np.asarray(predicted, dtype=float), np.asarray(keep, dtype=bool)
    measured = dataset.force
    scale = float(np.std(measured[keep]))
    inside = (dataset.t >= span[0]) & (dataset.t <= span[1])

    def part(mask):
        mask = mask & keep
        if not mask.any():
            return None
        return float(100.0 * np.sqrt(np.mean((predicted[mask] - measured[mask]) ** 2)) / scale)
    return part(inside), part(~inside)


def dataset_rows(datasets, scores: dict, steady: dict | None = None, ramps: dict | None = None) -> list:
    """One JSON row per test: ``{"file"`` (the path it was read from, or
    its name), ``"command"`` (constant, else None, with ``"command_range"``),
    ``"command_unit"``, ``"nrmse"`` [%]``}``, and, when ``steady`` and
    ``ramps`` are given (test name -> NRMSE [%] or None,
    :func:`steady_and_ramps`), ``"nrmse_steady"``, ``"nrmse_ramps"`` [%]
    (None where the test has no such part) and ``"steady"`` (``[t0, t1]``
    [s] of :attr:`Dataset.steady`, or None)."""
    rows = []
    for d in datasets:
        c = d.constant_command
        row = {"file": str(d.source) if d.source else d.name, "command": c, "command_unit": d.command_unit,
               "nrmse": scores[d.name]}
        if steady is not None and ramps is not None:
            row |= {"nrmse_steady": steady.get(d.name), "nrmse_ramps": ramps.get(d.name),
                    "steady": list(d.steady) if d.steady is not None else None}
        if c is None:
            row["command_range"] = [float(d.command.min()), float(d.command.max())]
        rows.append(row)
    return rows


def _percent(v) -> str:
    return f"{v:7.2f} %" if v is not None else f"{'-':>7s}  "


def _median(values) -> float | None:
    known = [v for v in values if v is not None]
    return float(np.median(known)) if known else None


@dataclass
class Prediction:
    """A damper's force on measured tests (:func:`predict`).

    Attributes
    ----------
    datasets : list of Dataset
    force : list of ndarray
        Predicted force [N] at each test's measured times.
    nrmse : dict
        Test name -> NRMSE [%] over the compared samples.
    skip : float
        Seconds at each test's start left out of the comparison.
    nrmse_steady, nrmse_ramps : dict, optional
        Test name -> NRMSE [%] over the compared samples inside the test's
        steady part and over those outside it, its amplitude ramps
        (:func:`steady_and_ramps`: both scaled as :attr:`nrmse`, so they
        split it); None for a part a test does not have. Given by
        :func:`predict` and :func:`fit`; None (not computed) for a
        prediction made otherwise.

    Notes
    -----
    The shipped preset ``sine-tests-modified-bouc-wen-saturating`` (fitted
    to the five 10 mm / 1 Hz tests, the 5 mm / 3 Hz ones held out) on the
    ten shipped sine tests, no ``--skip`` (``mrsuspension predict --damper
    sine-tests-modified-bouc-wen-saturating
    identification/data/mr-damper-sine-tests/*.txt``; measured, 3 s for the
    ten):

    ============  =======  ======  =====
    NRMSE [%]     overall  steady  ramps
    ============  =======  ======  =====
    10mm1Hz0A        5.22    3.52   8.62
    10mm1Hz0x25A     4.47    2.87   7.97
    10mm1Hz0x5A      4.10    2.07   7.91
    10mm1Hz0x75A     4.19    2.19   7.77
    10mm1Hz1A        4.45    2.46   8.44
    5mm3Hz0A        13.71   11.78  17.26
    5mm3Hz0x25A     11.71   11.72  11.69
    5mm3Hz0x5A       8.26    6.52  11.25
    5mm3Hz0x75A      8.02    7.54   9.04
    5mm3Hz1A         8.12    6.10  11.87
    median           6.62    4.81   8.83
    ============  =======  ======  =====

    On the fitted 10 mm tests the ramps' error is 2.4-3.8 times the steady
    part's, on the held-out 5 mm ones 1.0-2.0 times: per sample the model
    errs more while the amplitude changes (and from rest) than on the
    steady loops. The ramps hold 21-31 % of the samples, so the overall
    NRMSE mostly reflects the steady part.
    """

    datasets: list
    force: list
    nrmse: dict
    skip: float
    nrmse_steady: dict | None = None
    nrmse_ramps: dict | None = None

    @property
    def median_nrmse(self) -> float:
        return float(np.median(list(self.nrmse.values())))

    def to_dict(self, damper: str | None = None) -> dict:
        """What ``mrsuspension predict --json`` writes: ``{"damper", "tests",
        "nrmse" (the median, %), "skip" [s]}``, each test as
        :func:`dataset_rows` gives it (with ``nrmse_steady`` and
        ``nrmse_ramps`` when they were computed)."""
        return {"damper": damper, "tests": dataset_rows(self.datasets, self.nrmse, self.nrmse_steady,
                                                        self.nrmse_ramps),
                "nrmse": self.median_nrmse, "skip": self.skip}

    def to_dataframe(self):
        """Measured and predicted force sample by sample, every test one
        after the other, as a pandas DataFrame: ``test``, ``t`` [s], ``x``
        [m], ``v`` [m/s], ``command`` (the data's unit), ``force`` (measured)
        and ``predicted`` [N], and ``compared`` (False for the samples of
        :attr:`skip` left out of the NRMSE). Needs pandas."""
        from ..checks import import_pandas
        pd = import_pandas("to_dataframe")
        frames = [pd.DataFrame({"test": d.name, "t": d.t, "x": d.x, "v": d.v, "command": d.command,
                                "force": d.force, "predicted": f, "compared": d.t - d.t[0] >= self.skip})
                  for d, f in zip(self.datasets, self.force)]
        return pd.concat(frames, ignore_index=True)

    def report(self) -> str:
        """Each test's NRMSE [%] and the median, overall and, when computed,
        on the steady part and on the ramps (``-``: a test without that
        part): what ``mrsuspension predict`` prints."""
        if self.nrmse_steady is None or self.nrmse_ramps is None:
            lines = [f"{name:28s} NRMSE {v:7.2f} %" for name, v in self.nrmse.items()]
            return "\n".join([*lines, f"{'median':28s} NRMSE {self.median_nrmse:7.2f} %"])
        lines = [f"{'':28s}       {'overall':>9s} {'steady':>9s} {'ramps':>9s}"]
        for name, v in self.nrmse.items():
            lines.append(f"{name:28s} NRMSE {v:7.2f} % {_percent(self.nrmse_steady.get(name))} "
                         f"{_percent(self.nrmse_ramps.get(name))}")
        lines.append(f"{'median':28s} NRMSE {self.median_nrmse:7.2f} % "
                     f"{_percent(_median(self.nrmse_steady.values()))} {_percent(_median(self.nrmse_ramps.values()))}")
        return "\n".join(lines)

    def plot(self, label: str = "predicted", title: str | None = None):
        """Measured against predicted loops: force-velocity and
        force-displacement, one row per test. Returns a matplotlib Figure
        (no pyplot state)."""
        from matplotlib.figure import Figure
        n = len(self.datasets)
        fig = Figure(figsize=(9, 2.6 * n), layout="constrained")
        axes = fig.subplots(n, 2, squeeze=False)
        for row, (d, f) in enumerate(zip(self.datasets, self.force)):
            keep = d.t - d.t[0] >= self.skip
            for col, (x, xlabel) in enumerate(((d.v, "velocity [m/s]"), (d.x, "displacement [m]"))):
                ax = axes[row, col]
                ax.plot(x[keep], d.force[keep], color="0.55", lw=1.0, label="measured")
                ax.plot(x[keep], f[keep], color="C3", lw=1.0, label=label)
                ax.set_xlabel(xlabel)
                ax.set_ylabel("force [N]")
                ax.grid(alpha=0.3)
            axes[row, 0].set_title(f"{d.name}: NRMSE {self.nrmse[d.name]:.1f} %", fontsize=9, loc="left")
        axes[0, 1].legend(fontsize=8)
        if title:
            fig.suptitle(title, fontsize=10)
        return fig


@dataclass
class FitResult:
    """What :func:`fit` returns.

    Attributes
    ----------
    damper : Damper
        The fitted damper (its command unit is the data's).
    model : str
    values, stderr : dict of float
        Fitted value and standard error [SI] of each free parameter.
    fixed : dict of float
        The parameters held fixed, with their values.
    correlation : ndarray
        Correlation matrix of the free parameters (order of :attr:`free`).
    free : list of str
    nrmse : dict
        NRMSE [%] per test (name -> value) over the fitted samples.
    nrmse_overall : float
        Root mean square of the tests' NRMSE [%].
    status : str
        Ipopt's return status, or :data:`CONVERGED` when the fit's own
        least-squares test stopped Ipopt (the Gauss-Newton step shorter than
        :data:`STEP_TOLERANCE` standard errors).
    success : bool
    iterations : int
    wall_time : float
        Seconds of the fit.
    flat_directions : list of dict
        Directions the data hardly constrain: ``{"singular_value": relative to
        the largest, "direction": {name: weight}}`` (scaled parameters).
    starts : list of dict
        With ``starts > 1``: each start's final cost and status.
    at_bound : list of str
        Free parameters that ended on a bound the gradient presses them on
        (their standard errors are those of unconstrained estimates).
    held : dict of str
        Why each held parameter (:attr:`fixed`) was held: the model's own
        holds (:attr:`Damper.fit_holds`), the command's dynamics on
        constant-command tests, the user's ``fix``, or a flat direction the
        fit found (held at its start value; ``free=`` frees it).
    datasets : list of Dataset
    prediction : Prediction
        The fitted damper's force on the fitted tests: the fit's own
        simulation at the optimum (:func:`predict` of :attr:`damper` gives
        the same force, to about 1e-13 of its spread).
    """

    damper: Damper
    model: str
    values: dict
    stderr: dict
    fixed: dict
    correlation: np.ndarray
    free: list
    nrmse: dict
    nrmse_overall: float
    status: str
    success: bool
    iterations: int
    wall_time: float
    flat_directions: list = field(default_factory=list)
    starts: list = field(default_factory=list)
    at_bound: list = field(default_factory=list)
    held: dict = field(default_factory=dict)
    datasets: list = field(default_factory=list, repr=False)
    prediction: Prediction | None = field(default=None, repr=False)

    @property
    def nrmse_steady(self) -> dict:
        """NRMSE [%] per test over the fitted samples inside its steady part
        (None for a test without one): :attr:`Prediction.nrmse_steady` of
        :attr:`prediction`."""
        return dict((self.prediction.nrmse_steady or {}) if self.prediction is not None else {})

    @property
    def nrmse_ramps(self) -> dict:
        """NRMSE [%] per test over the fitted samples outside its steady
        part, the amplitude ramps (None for a test without them), scaled as
        :attr:`nrmse`: :attr:`Prediction.nrmse_ramps` of :attr:`prediction`."""
        return dict((self.prediction.nrmse_ramps or {}) if self.prediction is not None else {})

    def fitted_ranges(self) -> tuple[tuple[float, float], tuple[float, float]]:
        """``((v_min, v_max), (x_min, x_max))``: the piston velocity [m/s]
        and stroke [m] the fitted samples span (after ``skip``). Outside
        them the fitted force is an extrapolation; the measured sine tests
        reach 0.088 m/s, a car on an ISO C road 0.5 m/s."""
        skip = self.prediction.skip if self.prediction is not None else 0.0
        v = np.concatenate([d.v[d.t - d.t[0] >= skip] for d in self.datasets])
        x = np.concatenate([d.x[d.t - d.t[0] >= skip] for d in self.datasets])
        return (float(v.min()), float(v.max())), (float(x.min()), float(x.max()))

    def to_preset(self, path, *, name: str | None = None, description: str = "", overwrite: bool = False,
                  held_out: "Prediction | None" = None, out=None):
        """Write the fitted damper as a preset in the ``models/`` format.

        Its ``source`` names the data and the fit; its ``[provenance]`` table
        records the data files, the model, the date, the free and fixed
        parameters with standard errors, and the NRMSE per test, so
        ``simulate``, ``loops`` and ``compare`` use it as any preset and a
        reader sees how good it is. The command's unit and range are the
        data's. Written atomically; an existing file is not replaced unless
        ``overwrite``. ``held_out``: a prediction of tests not fitted
        (:func:`predict`), recorded as the preset's validation. ``out``: a
        transaction of other files (:func:`mrsuspension.fileio.outputs`) to
        write the preset in, placed all or none with them when it commits;
        by default the preset is its own.

        Returns
        -------
        pathlib.Path

        Raises
        ------
        FitError
            If the fit did not converge (:attr:`success` is false).
        """
        import datetime

        from ..fileio import check_output
        from ..model.presets import write_preset
        if not self.success:
            raise FitError(self.status, "a fit that did not converge is not written as a preset: raise max_iter, "
                           "start from other values (start=) or free fewer parameters (fix=), then fit again")
        target = check_output(path, "preset", overwrite)
        if target.suffix.lower() != ".toml":
            raise BadInput(f"preset {target}: a preset is a .toml file")
        name = name or target.stem
        files = [_recorded_source(d.source) for d in self.datasets]
        units = {q.name: q.unit for q in self.damper.parameters.values()}
        spec = self.damper.command
        doc = {"kind": "damper", "model": self.model, "name": name,
               "description": description or f"{self.model} fitted to {len(files)} measured test(s)",
               "source": f"fitted with mrsuspension.fit (Ipopt, output-error least squares) to "
                         f"{', '.join(Path(f).name for f in files)}; NRMSE overall {self.nrmse_overall:.2f} %"}
        if spec.kind != "none":
            doc["command"] = {"kind": spec.kind, "min": float(spec.min), "max": float(spec.max)}
        doc["parameters"] = {k: {"value": float(q.value), "unit": units.get(k, "")}
                             for k, q in self.damper.parameters.items()}
        (v_lo, v_hi), (x_lo, x_hi) = self.fitted_ranges()
        prov = {"fitted": datetime.date.today().isoformat(), "model": self.model, "data": files,
                "status": self.status, "iterations": int(self.iterations),
                "nrmse_overall_percent": float(self.nrmse_overall), "free": list(self.free),
                "fixed": list(self.fixed), "velocity_range": [float(v_lo), float(v_hi)],
                "stroke_range": [float(x_lo), float(x_hi)]}
        if held_out is not None:
            prov["held_out_data"] = [_recorded_source(d.source) for d in held_out.datasets]
            prov["held_out_median_percent"] = float(held_out.median_nrmse)
        prov["nrmse_percent"] = {k: float(v) for k, v in self.nrmse.items()}
        if self.held:
            prov["held"] = dict(self.held)
        prov["stderr"] = {k: float(v) for k, v in self.stderr.items()}
        if held_out is not None:
            prov["held_out_nrmse_percent"] = {k: float(v) for k, v in held_out.nrmse.items()}
        doc["provenance"] = prov
        header = ("A damper preset written by FitResult.to_preset (mrsuspension identify --out).\n"
                  "provenance.velocity_range [m/s] and stroke_range [m]: the fitted samples' ranges;\n"
                  "outside them the force is an extrapolation. provenance.stderr: standard errors in\n"
                  "the parameters' units (inf: a direction the data do not constrain).")
        return write_preset(target, doc, header=header, overwrite=overwrite, out=out)

    def plot(self, datasets=None, prediction: "Prediction | None" = None):
        """Measured against fitted loops: force-velocity and force-displacement,
        one row per test (the fitted tests, or ``datasets`` predicted by the
        fitted damper). Returns a matplotlib Figure (no pyplot state)."""
        if datasets is not None and prediction is None:
            from .fitting import predict  # the fit's module imports this one
            prediction = predict(self.damper, datasets, skip=self.prediction.skip if self.prediction else 0.0)
        pred = prediction or self.prediction
        return pred.plot(label="fitted" if pred is self.prediction else "predicted", title=self.model)

    def _steady_and_ramps_line(self) -> list:
        """The NRMSE per test on its steady part and on its ramps, as one
        line of the report (none when no test has a steady part)."""
        steady, ramps = self.nrmse_steady, self.nrmse_ramps
        if not any(v is not None for v in (*steady.values(), *ramps.values())):
            return []
        def pc(v):
            return "-" if v is None else f"{v:.2f}"
        return ["NRMSE steady part / ramps (per test, %): "
                + ", ".join(f"{k} {pc(steady.get(k))} / {pc(ramps.get(k))}" for k in self.nrmse)]

    def _fitted_samples(self) -> str:
        """Which samples the residual took: the tests' steady parts and ramps
        are said, so a reader knows whether the ramps were fitted."""
        skip = self.prediction.skip if self.prediction is not None else 0.0
        used = sum(int(np.count_nonzero(d.t - d.t[0] >= skip)) for d in self.datasets)
        total = sum(d.n for d in self.datasets)
        ramps = sum(1 for d in self.datasets if d.steady is not None
                    and (d.steady[0] - d.t[0] > skip or d.t[-1] - d.steady[1] > 0))
        where = f"every sample after the first {skip:g} s of each test" if skip else "every sample"
        note = (f"; {ramps} test(s) have amplitude ramps outside their steady part, fitted with the rest"
                if ramps else "")
        return f"fitted: {where} ({used} of {total}){note}"

    def to_dict(self) -> dict:
        """What ``mrsuspension identify --json`` writes: ``model``,
        ``parameters`` (``{name: {"value", "stderr"}}`` in SI, ``stderr``
        None where the data give none; held ones with ``"held": True``,
        and ``"fixed": True``, its former name, kept for readers of it),
        ``held`` (name -> reason, for the same parameters), ``at_bound``, ``nrmse`` (overall, %),
        ``tests`` (:func:`dataset_rows`: each test's ``nrmse``, and its
        ``nrmse_steady`` and ``nrmse_ramps``), ``status``, ``success``,
        ``iterations``, ``seconds``."""
        return {"model": self.model,
                "parameters": {k: {"value": self.values[k],
                                   "stderr": self.stderr[k] if math.isfinite(self.stderr[k]) else None}
                               for k in self.free}
                | {k: {"value": v, "stderr": None, "held": True, "fixed": True} for k, v in self.fixed.items()},
                "held": dict(self.held), "at_bound": list(self.at_bound),
                "nrmse": self.nrmse_overall, "tests": dataset_rows(self.datasets, self.nrmse, *self._parts()),
                "status": self.status, "success": self.success, "iterations": self.iterations,
                "seconds": self.wall_time}

    def _parts(self) -> tuple:
        pred = self.prediction
        if pred is None or pred.nrmse_steady is None or pred.nrmse_ramps is None:
            return None, None
        return pred.nrmse_steady, pred.nrmse_ramps

    def to_dataframe(self):
        """The parameters as a pandas DataFrame: ``value``, ``stderr`` (NaN
        where the data give none), ``unit`` and ``held`` (why it was held,
        empty when free) per parameter, SI. Needs pandas."""
        from ..checks import import_pandas
        pd = import_pandas("to_dataframe")
        units = {k: p.unit for k, p in self.damper.parameters.items()}
        rows = {k: {"value": self.values[k], "stderr": self.stderr[k], "unit": units.get(k, ""), "held": ""}
                for k in self.free}
        rows |= {k: {"value": v, "stderr": math.nan, "unit": units.get(k, ""), "held": self.held.get(k, "fixed")}
                 for k, v in self.fixed.items()}
        return pd.DataFrame(rows).T.rename_axis("parameter")

    def report(self) -> str:
        """The fit as text: values with standard errors, strong correlations,
        NRMSE per test, the solver's status."""
        units = {q.name: q.unit for q in self.damper.parameters.values()}
        lines = [f"fit of {self.model} to {len(self.nrmse)} test(s): {self.status} after {self.iterations} "
                 f"iterations, {self.wall_time:.1f} s",
                 f"NRMSE overall {self.nrmse_overall:.2f} % (per test: "
                 + ", ".join(f"{k} {v:.2f} %" for k, v in self.nrmse.items()) + ")",
                 *self._steady_and_ramps_line(), self._fitted_samples(), "",
                 f"{'parameter':12s} {'value':>14s} {'std error':>12s} {'rel':>8s}  unit"]
        for k in self.free:
            v, e = self.values[k], self.stderr[k]
            if k in self.at_bound:
                # held by its bound: the standard error is that of an unconstrained estimate
                lines.append(f"{k:12s} {v:14.6g} {e:12.3g} {'at bound':>8s}  {units.get(k, '')}")
                continue
            if not math.isfinite(e):  # along a flat direction: the data do not set it
                lines.append(f"{k:12s} {v:14.6g} {'unresolved':>12s} {'':8s}  {units.get(k, '')}")
                continue
            rel = abs(e / v) * 100 if v else math.inf
            lines.append(f"{k:12s} {v:14.6g} {e:12.3g} {rel:7.2g}%  {units.get(k, '')}")
        for k, v in self.fixed.items():
            lines.append(f"{k:12s} {v:14.6g} {'(held)':>12s} {'':8s}  {units.get(k, '')}")
        if self.held:
            lines += ["", "held, and why:"]
            lines += [f"  {k}: {why}" for k, why in self.held.items()]
        strong = [(self.free[i], self.free[j], self.correlation[i, j]) for i in range(len(self.free))
                  for j in range(i + 1, len(self.free)) if abs(self.correlation[i, j]) > 0.9]
        if strong:
            lines += ["", "correlations above 0.9 in magnitude:"]
            lines += [f"  {a} - {b}: {r:+.3f}" for a, b, r in sorted(strong, key=lambda q: -abs(q[2]))]
        for d in self.flat_directions:
            lines.append(f"near-flat direction (singular value {d['singular_value']:.1e} of the largest): "
                         + ", ".join(f"{k} {w:+.2f}" for k, w in d["direction"].items()))
        return "\n".join(lines)


def _recorded_source(source) -> str:
    """A test's file as a preset records it: the shipped sine tests by their
    place in the repository (not this machine's path), others as given."""
    from .data import SINE_FOLDER, sine_tests_folder
    path = Path(str(source))
    try:
        shipped = sine_tests_folder()
    except DatasetError:
        return str(source)
    try:
        return (SINE_FOLDER / path.resolve().relative_to(shipped.resolve())).as_posix()
    except ValueError:
        return str(source)


def command_unit(datasets) -> str:
    units = {d.command_unit for d in datasets}
    if len(units) > 1:
        raise DatasetError(f"the tests' commands are in different units ({', '.join(sorted(units))}): fit "
                           f"tests of one command unit together")
    return units.pop()
