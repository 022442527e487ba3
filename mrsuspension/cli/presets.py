"""``mrsuspension presets``: the vehicle and damper presets shipped in
``models/``, with each fitted preset's quality."""

from __future__ import annotations

def add_parser(sub) -> None:
    """Add ``mrsuspension presets`` to the command line's subparsers."""
    sub.add_parser("presets", help="list the vehicle and damper presets in models/")


def run(args) -> int:
    from ..model.presets import list_presets, models_dir
    from .tables import print_rows

    print(f"presets in {models_dir()}")
    presets = list_presets()
    wn = max([22] + [len(p.name) for p in presets])
    wm = max([20] + [len(p.model) for p in presets])
    rows = [(p.kind, p.name, p.model, p.fit_quality() or p.description[:70]) for p in presets]
    # the last column wraps on a terminal; padded (a pipe, or without rich) the longest line is 158 characters
    print_rows(rows, "\n".join(f"  {kind:8s} {name:{wn}s} {model:{wm}s} {what}" for kind, name, model, what in rows))
    return 0
