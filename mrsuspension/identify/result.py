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


def dataset_rows(datasets, scores: dict) -> list:
    """One JSON row per test: ``{"file"`` (the path it was read from, or
    its name), ``"command"`` (constant, else None, with ``"command_range"``),
    ``"command_unit"``, ``"nrmse"`` [%]``}``."""
    rows = []
    for d in datasets:
        c = d.constant_command
        row = {"file": str(d.source) if d.source else d.name, "command": c, "command_unit": d.command_unit,
               "nrmse": scores[d.name]}
        if c is None:
            row["command_range"] = [float(d.command.min()), float(d.command.max())]
        rows.append(row)
    return rows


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
    """

    datasets: list
    force: list
    nrmse: dict
    skip: float

    @property
    def median_nrmse(self) -> float:
        return float(np.median(list(self.nrmse.values())))

    def to_dict(self, damper: str | None = None) -> dict:
        """What ``mrsuspension predict --json`` writes: ``{"damper", "tests",
        "nrmse" (the median, %), "skip" [s]}``, each test as
        :func:`dataset_rows` gives it."""
        return {"damper": damper, "tests": dataset_rows(self.datasets, self.nrmse), "nrmse": self.median_nrmse,
                "skip": self.skip}

    def report(self) -> str:
        """Each test's NRMSE [%] and the median: what ``mrsuspension predict`` prints."""
        lines = [f"{name:28s} NRMSE {v:7.2f} %" for name, v in self.nrmse.items()]
        return "\n".join([*lines, f"{'median':28s} NRMSE {self.median_nrmse:7.2f} %"])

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
                           "start from other values or free fewer parameters, then fit again")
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
        None where the data give none; held ones with ``"fixed": True``),
        ``held`` (name -> reason), ``at_bound``, ``nrmse`` (overall, %),
        ``tests`` (:func:`dataset_rows`), ``status``, ``success``,
        ``iterations``, ``seconds``."""
        return {"model": self.model,
                "parameters": {k: {"value": self.values[k],
                                   "stderr": self.stderr[k] if math.isfinite(self.stderr[k]) else None}
                               for k in self.free}
                | {k: {"value": v, "stderr": None, "fixed": True} for k, v in self.fixed.items()},
                "held": dict(self.held), "at_bound": list(self.at_bound),
                "nrmse": self.nrmse_overall, "tests": dataset_rows(self.datasets, self.nrmse),
                "status": self.status, "success": self.success, "iterations": self.iterations,
                "seconds": self.wall_time}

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
                 self._fitted_samples(), "",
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
