"""The damper catalogue.

Each damper model is a :class:`~mrsuspension.dampers.base.Damper` subclass
in a small module per family:

=====================  ==========================================  ===================
catalogue name         class                                       thesis equations
=====================  ==========================================  ===================
``passive``            :class:`~.passive.Passive`                  3.1 (``C_b``)
``bingham``            :class:`~.bingham.Bingham`                  3.7
``bingham-extended``   :class:`~.bingham.ExtendedBingham`          3.10-3.11
``bouc-wen``           :class:`~.boucwen.BoucWen`                  3.13-3.14
``modified-bouc-wen``  :class:`~.boucwen.ModifiedBoucWen`          3.15-3.19
``modified-bouc-wen-   :class:`~.boucwen.ShearThinningBoucWen`     3.15-3.19, quadratic
shear-thinning``                                                   command laws, thinning c0
``modified-bouc-wen-   :class:`~.boucwen.SaturatingBoucWen`        the above, laws in a
saturating``                                                       saturating field
``modified-bouc-wen-   :class:`~.boucwen.DahlBoucWen`              the above with Dahl
dahl``                                                             friction (3.24) in parallel
``dahl``               :class:`~.dahl.Dahl`                        3.24-3.25
``modified-dahl``      :class:`~.dahl.ModifiedDahl`                3.26-3.27
``lugre``              :class:`~.lugre.LuGre`                      3.28-3.31
``modified-lugre-1``   :class:`~.lugre.ModifiedLuGre1`             3.32-3.33
``modified-lugre-2``   :class:`~.lugre.ModifiedLuGre2`             3.34-3.35
``modified-lugre-3``   :class:`~.lugre.ModifiedLuGre3`             3.36-3.37
=====================  ==========================================  ===================

Two reference devices for control comparisons, built by :func:`damper` too
(:data:`REFERENCE_DEVICES`): ``ideal-active`` (:class:`~.ideal.IdealActive`)
and ``ideal-semi-active`` (:class:`~.ideal.IdealSemiActive`).

Use :func:`damper` to build one by catalogue name, or a preset with
:func:`mrsuspension.model.presets.load_damper`.
"""

from __future__ import annotations

import importlib

from .base import DEFAULT_SMOOTHING, CommandSpec, Damper, DamperEquations

__all__ = ["CATALOGUE", "REFERENCE_DEVICES", "Damper", "DamperEquations", "CommandSpec", "DEFAULT_SMOOTHING",
           "damper", "damper_class", "catalogue"]

#: catalogue name -> (module, class name); modules load on first use.
CATALOGUE: dict[str, tuple[str, str]] = {
    "passive": ("passive", "Passive"),
    "bingham": ("bingham", "Bingham"),
    "bingham-extended": ("bingham", "ExtendedBingham"),
    "bouc-wen": ("boucwen", "BoucWen"),
    "modified-bouc-wen": ("boucwen", "ModifiedBoucWen"),
    "modified-bouc-wen-shear-thinning": ("boucwen", "ShearThinningBoucWen"),
    "modified-bouc-wen-saturating": ("boucwen", "SaturatingBoucWen"),
    "modified-bouc-wen-dahl": ("boucwen", "DahlBoucWen"),
    "dahl": ("dahl", "Dahl"),
    "modified-dahl": ("dahl", "ModifiedDahl"),
    "lugre": ("lugre", "LuGre"),
    "modified-lugre-1": ("lugre", "ModifiedLuGre1"),
    "modified-lugre-2": ("lugre", "ModifiedLuGre2"),
    "modified-lugre-3": ("lugre", "ModifiedLuGre3"),
}

#: Reference devices of the controller comparison (no MR dynamics; the
#: command is a force): built by :func:`damper` like the catalogue's models,
#: but not MR damper models, so not in :func:`catalogue`.
REFERENCE_DEVICES: dict[str, tuple[str, str]] = {
    "ideal-active": ("ideal", "IdealActive"),
    "ideal-semi-active": ("ideal", "IdealSemiActive"),
}


def catalogue() -> list[str]:
    """Names of every damper model, in catalogue order.

    Examples
    --------
    >>> import mrsuspension as ms
    >>> ms.catalogue()[:3]
    ['passive', 'bingham', 'bingham-extended']
    """
    return list(CATALOGUE)


def damper_class(model: str) -> type[Damper]:
    """The class of a catalogue model name.

    Raises
    ------
    ValueError
        If ``model`` is not a catalogue name.
    """
    try:
        module, cls = CATALOGUE[model] if model in CATALOGUE else REFERENCE_DEVICES[model]
    except KeyError:
        raise ValueError(f"unknown damper model {model!r}; the catalogue has: "
                         f"{', '.join(CATALOGUE)}") from None
    return getattr(importlib.import_module(f"{__name__}.{module}"), cls)


def damper(model: str, parameters=None, **kwargs) -> Damper:
    """Build a damper by catalogue name.

    Parameters
    ----------
    model : str
        Catalogue name, for example ``'modified-bouc-wen'``.
    parameters : mapping or Parameters, optional
        SI values; see the model class for names and units.
    **kwargs
        ``command``, ``smoothing``, ``name``, ``source``: see :class:`Damper`.

    Examples
    --------
    Bingham's model with SI values (the unnamed ones at the model's defaults):

    >>> import mrsuspension as ms
    >>> ms.damper("bingham", {"c0": 2000.0, "fc": 60.0}).parameters
    Parameters(c0=2000 N s/m, fc=60 N, fc_b=0 N/1, f0=0 N)
    """
    return damper_class(model)(parameters, **kwargs)
