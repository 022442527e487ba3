"""``mrsuspension presets``: the vehicle and damper presets shipped in
``models/``, with each fitted preset's quality."""

from __future__ import annotations

def add_parser(sub) -> None:
    """Add ``mrsuspension presets`` to the command line's subparsers."""
    sub.add_parser("presets", help="list the vehicle and damper presets in models/")


def run(args) -> int:
    from ..model.presets import list_presets, models_dir

    print(f"presets in {models_dir()}")
    presets = list_presets()
    wn = max([22] + [len(p.name) for p in presets])
    wm = max([20] + [len(p.model) for p in presets])
    for p in presets:
        quality = p.fit_quality()
        print(f"  {p.kind:8s} {p.name:{wn}s} {p.model:{wm}s} {quality or p.description[:70]}")
    return 0
