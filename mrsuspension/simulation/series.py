"""What every result with time series offers: its samples by name, a table
of columns with units, strict JSON (:meth:`TimeSeries.to_dict`) and a
pandas DataFrame (:meth:`TimeSeries.to_dataframe`). A simulation
(:class:`~mrsuspension.simulation.simulator.SimulationResult`) and a closed
loop (:class:`~mrsuspension.control.feedback.ClosedLoopResult`) are both."""

from __future__ import annotations

import numpy as np

from ..checks import import_pandas
from ..fileio import json_ready

__all__ = ["TimeSeries"]


class TimeSeries:
    """Mixin of a result holding ``t`` [s] (``None`` when only the metrics
    were kept), ``states`` and ``signals`` (dicts of arrays, SI), ``units``
    and ``metrics``."""

    #: How a result that kept no time series says how to keep them.
    KEEP_HINT = "the run kept only its metrics"

    def __getitem__(self, name: str) -> np.ndarray:
        if self.t is None:
            raise KeyError(f"no signal {name!r}: {self.KEEP_HINT}")
        if name == "t":
            return self.t
        if name in self.states:
            return self.states[name]
        if name in self.signals:
            return self.signals[name]
        raise KeyError(f"no signal {name!r}; available: {', '.join(['t', *self.states, *self.signals])}")

    def columns(self) -> list[tuple[str, str, np.ndarray]]:
        """``[(name, unit, values), ...]``: time, then every state and signal."""
        if self.t is None:
            return []
        return [("t", "s", self.t)] + [(k, self.units.get(k, ""), v) for k, v in {**self.states, **self.signals}.items()]

    def to_dict(self) -> dict:
        """``{"metrics", "units", "t", "signals"}`` with lists (strict JSON:
        NaN and infinity as ``None``); ``signals`` holds the states too."""
        signals = {k: np.asarray(v).tolist() for k, v in {**self.states, **self.signals}.items()}
        return {"metrics": {k: json_ready(v) for k, v in self.metrics.items()},
                "units": dict(self.units), "t": [] if self.t is None else self.t.tolist(), "signals": signals}

    def to_dataframe(self):
        """The time series as a pandas DataFrame indexed by time [s].

        Columns are the states and signals (a signal one sample shorter than
        the time, a command held over the last interval, is padded with its
        last value); ``df.attrs['units']`` maps each to its unit. Needs
        pandas (``pip install 'mrsuspension[tables]'``).
        """
        pd = import_pandas("to_dataframe")
        if self.t is None:
            raise ValueError(self.KEEP_HINT)
        n = len(self.t)
        cols = {}
        for k, v in {**self.states, **self.signals}.items():
            v = np.asarray(v)
            cols[k] = np.r_[v, v[-1:]] if v.ndim == 1 and v.size == n - 1 else v
        df = pd.DataFrame(cols, index=pd.Index(self.t, name="t"))
        df.attrs["units"] = {"t": "s", **self.units}
        return df

    def metrics_rows(self) -> list[str]:
        """Every metric as ``name unit value``, with a heading line."""
        from .metrics import METRIC_UNITS
        units = {**METRIC_UNITS, **{k: self.units.get(k, "") for k in self.metrics if k not in METRIC_UNITS}}
        rows = [f"{k:28s} {units[k]:8s} {v:12.5g}" for k, v in self.metrics.items() if isinstance(v, (int, float))]
        return [f"{'metric':28s} {'unit':8s} {'value':>12s}", *rows]
