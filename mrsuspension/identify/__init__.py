"""Identification: measured force data (:mod:`~mrsuspension.identify.data`:
reading, checks, the shipped sine tests), simulated tests with seeded noise
(:mod:`~mrsuspension.identify.synthetic`: sine and random excitation), the
output-error fit with Ipopt (:mod:`~mrsuspension.identify.fitting`, ``ms.fit``
and ``ms.predict``) and validation on held-out tests
(:mod:`~mrsuspension.identify.validation`)."""

from .._lazy import submodules

__getattr__ = submodules(__name__)
