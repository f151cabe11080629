"""The runners of :func:`femmelan.simulation.simulate`: finite elements and the modal solver
(:class:`~.modal.ModalRun` imported on first use, with the modal integrators and
``scipy.integrate``, which a finite-element run does not need)."""
from .base import Rejection, RestartError, Result, Run, SimulationError, Terminated, build_model, build_space
from .fe import FERun, build_scheme

__all__ = ["Run", "FERun", "ModalRun", "Result", "SimulationError", "RestartError", "Rejection", "Terminated", "build_model",
           "build_space", "build_scheme"]


def __getattr__(name: str):
    if name == "ModalRun":
        from .modal import ModalRun

        return ModalRun
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
