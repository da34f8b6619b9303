"""Linearisation of the plant variants for controller design with python-control."""

from .linear import linearize

__all__ = ["linearize"]
