"""Sine modes: projection of FE fields, the modal Galerkin model and its time integration.

The integrators (:mod:`.solver`, :mod:`.dop853`) are imported on first use: they import
``scipy.integrate`` (about 0.2 s), which a finite-element run, needing only the projection,
does not."""
from .galerkin import GalerkinModel, quadrature_points
from .projection import SineProjector, projection_points

__all__ = ["SineProjector", "projection_points", "GalerkinModel", "ModalIntegrationError", "ModalSolution",
           "quadrature_points", "solve_modal"]

_SOLVER = ("ModalIntegrationError", "ModalSolution", "solve_modal")


def __getattr__(name: str):
    if name in _SOLVER:
        from . import solver

        return getattr(solver, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
