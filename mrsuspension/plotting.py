"""Matplotlib figures of simulations and damper loops (edges only: the core returns data).

Long runs are drawn from an :class:`Envelope`: per bucket of consecutive
samples, the smallest and largest value at the times they occur. The line
through them looks like the line through every sample, at a few thousand
points whatever the run's length, and it can be filled while a run streams
(``simulate(..., on_chunk=envelope.add)``) without keeping the signals.
"""

from __future__ import annotations

import io
import math

import numpy as np

__all__ = ["Envelope", "plot_simulation", "plot_loops", "figure_bytes", "PLOTTED"]

#: Signals :func:`plot_simulation` draws.
PLOTTED = ("z_b", "body_acceleration", "suspension_deflection", "damper_force", "road_displacement")


def pyplot():
    """matplotlib.pyplot, on a headless backend where no display can be used."""
    import matplotlib
    if matplotlib.get_backend().lower() not in ("agg", "module://matplotlib_inline.backend_inline"):
        try:
            import matplotlib.pyplot
        except Exception:  # pragma: no cover - headless without a usable backend
            matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


class Envelope:
    """Min/max envelope of signals streamed chunk by chunk, for plotting.

    Parameters
    ----------
    samples : int
        Number of samples the run will have.
    names : sequence of str
        Signals to keep.
    buckets : int
        About this many buckets; runs of at most ``2 buckets`` samples are
        kept whole.

    Call the instance (or :meth:`add`) with each chunk ``(t, values)``, in
    order, then read ``series(name) -> (t, y)``.
    """

    def __init__(self, samples: int, names=PLOTTED, buckets: int = 2000):
        self.names = tuple(names)
        self.size = max(1, math.ceil(samples / buckets)) if samples > 2 * buckets else 1
        self._pending_t = np.zeros(0)
        self._pending = {n: np.zeros(0) for n in self.names}
        self._out_t = {n: [] for n in self.names}
        self._out_y = {n: [] for n in self.names}
        self.equilibrium = None

    def __call__(self, t, values) -> None:
        self.add(t, values)

    def add(self, t, values) -> None:
        """Take the next chunk: times ``t`` [s] and ``{name: samples}``."""
        self._pending_t = np.r_[self._pending_t, t]
        for n in self.names:
            self._pending[n] = np.r_[self._pending[n], values[n]]
        full = (self._pending_t.size // self.size) * self.size
        if full:
            self._emit(slice(0, full))

    def _emit(self, part: slice) -> None:
        t = self._pending_t[part]
        b = self.size
        rows = np.arange(t.size // b if b > 1 else t.size)
        for n in self.names:
            y = self._pending[n][part]
            if b == 1:
                self._out_t[n].append(t)
                self._out_y[n].append(y)
                continue
            yy, tt = y.reshape(-1, b), t.reshape(-1, b)
            lo, hi = np.argmin(yy, axis=1), np.argmax(yy, axis=1)
            first, last = np.minimum(lo, hi), np.maximum(lo, hi)
            # each bucket's two extremes, in the order they happen
            self._out_t[n].append(np.column_stack([tt[rows, first], tt[rows, last]]).ravel())
            self._out_y[n].append(np.column_stack([yy[rows, first], yy[rows, last]]).ravel())
        rest = slice(part.stop, None)
        self._pending_t = self._pending_t[rest]
        for n in self.names:
            self._pending[n] = self._pending[n][rest]

    def series(self, name: str) -> tuple[np.ndarray, np.ndarray]:
        """``(t, y)`` of the envelope of ``name`` (the last, partial bucket included)."""
        t = np.concatenate(self._out_t[name] + [self._pending_t])
        y = np.concatenate(self._out_y[name] + [self._pending[name]])
        return t, y


def _series(run, name):
    """``(t, y)`` to draw: from an Envelope, or from a result (decimated if long)."""
    if isinstance(run, Envelope):
        return run.series(name)
    if run.t.size <= 4000:
        return run.t, run[name]
    env = Envelope(run.t.size, (name,))
    env.add(run.t, {name: run[name]})
    return env.series(name)


def plot_simulation(results: dict, title: str = "", equilibria: dict | None = None):
    """Body displacement and acceleration, suspension travel and damper force.

    Parameters
    ----------
    results : dict of str to SimulationResult or Envelope
        Label -> a result that kept its signals, or the envelope of one that
        streamed them; all are drawn on the same axes.
    title : str
    equilibria : dict of str to dict, optional
        Label -> the run's equilibrium (``result.equilibrium``), for entries
        given as envelopes; displacements are drawn from it.

    Returns
    -------
    matplotlib.figure.Figure
    """
    plt = pyplot()
    fig, axes = plt.subplots(2, 2, figsize=(11, 7), sharex=True)

    def offset(label, run, group, name):
        eq = run.equilibrium if hasattr(run, "equilibrium") and run.equilibrium is not None \
            else (equilibria or {}).get(label)
        return float(eq[group][name]) if eq else 0.0

    panels = [("body displacement [mm]", "z_b", 1e3, "states"),
              ("body acceleration [m/s$^2$]", "body_acceleration", 1.0, None),
              ("suspension travel [mm]", "suspension_deflection", 1e3, "signals"),
              ("damper force [N]", "damper_force", 1.0, None)]
    for ax, (label, name, scale, group) in zip(axes.flat, panels):
        for run_label, run in results.items():
            t, y = _series(run, name)
            base = offset(run_label, run, group, name) if group else 0.0
            ax.plot(t, scale * (y - base), label=run_label, lw=1.2)
        ax.set_ylabel(label)
        ax.grid(True, alpha=0.3)
    first = next(iter(results.values()))
    t, zr = _series(first, "road_displacement")
    axes[0, 0].plot(t, 1e3 * zr, "k:", lw=1, label="road")
    for ax in axes[1]:
        ax.set_xlabel("time [s]")
    axes[0, 0].legend(fontsize=8)
    fig.suptitle(title)
    fig.tight_layout()
    return fig


def plot_loops(loops, title: str = ""):
    """Force-velocity and force-displacement loops side by side (thesis Fig. 5-4, 5-5).

    Parameters
    ----------
    loops : list of Loop
    title : str
    """
    plt = pyplot()
    fig, (ax_v, ax_x) = plt.subplots(1, 2, figsize=(11, 4.5))
    for lp in loops:
        label = f"{lp.command:g} {lp.unit}".strip() if hasattr(lp, "unit") else f"{lp.command:g}"
        ax_v.plot(1e3 * lp.v, lp.force, label=label)
        ax_x.plot(1e3 * lp.x, lp.force, label=label)
    ax_v.set_xlabel("velocity [mm/s]")
    ax_x.set_xlabel("displacement [mm]")
    for ax in (ax_v, ax_x):
        ax.set_ylabel("force [N]")
        ax.grid(True, alpha=0.3)
        ax.axhline(0, color="k", lw=0.5)
    ax_v.legend(title="command", fontsize=8)
    fig.suptitle(title)
    fig.tight_layout()
    return fig


def figure_bytes(fig, fmt: str = "png", dpi: float = 120, keep_open: bool = False) -> bytes:
    """Render a figure to bytes (for atomic writing), closing it if pyplot
    manages it (unless ``keep_open``: the same figure in another format
    next). A figure made without pyplot (``Figure()``, as the report and
    thesis draw theirs, free of pyplot's global state) renders the same way:
    ``savefig`` picks the canvas for the format."""
    buf = io.BytesIO()
    fig.savefig(buf, format=fmt, dpi=dpi)
    if not keep_open:
        close(fig)
    return buf.getvalue()


def close(fig) -> None:
    """Close ``fig`` if pyplot manages it (a figure made without pyplot has
    nothing to close)."""
    if getattr(fig.canvas, "manager", None) is not None:
        pyplot().close(fig)
