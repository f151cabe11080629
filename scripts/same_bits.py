"""Bit-for-bit comparison of the nonlinear assembly between two versions of femmelan.

    PYTHONPATH=/path/to/other/tree python scripts/same_bits.py dump /tmp/other.npz
    python scripts/same_bits.py dump /tmp/this.npz
    python scripts/same_bits.py compare /tmp/other.npz /tmp/this.npz

``dump`` runs six models (the Tacoma case at N = 64 and 512, a graded mesh of 37
elements, the driven damped case, the same with its load 3 m off the axis (a torque),
the elastic hangers) 120 Newmark steps of 10 ms and
saves, at the state reached and at a perturbed one, the residual, band and cable
gradients of ``assembly.add_nonlinear`` with and without the tangent, the cable energy
and lengths, the discrete gradient between the two states, and the state itself.
``compare`` lists the arrays that are not identical (``np.array_equal``), with the largest
difference.  Used to show that a rewrite of a kernel (the element-vectorised cable kernels)
changes no bit.
"""

from __future__ import annotations

import argparse
import sys

import numpy as np

CASES = {"tacoma64": (None, ["mesh.elements=64"]),
         "graded37": (None, ["mesh.elements=37", "mesh.grading=0.6"]),
         "n512": (None, ["mesh.elements=512"]),
         "driven": ("cases/driven9.toml", ["mesh.elements=48"]),
         "eccentric": ("cases/driven9.toml", ["mesh.elements=48", "load.0.e=3.0"]),  # the loads' torque
         "elastic": (None, ["mesh.elements=40", "hangers.model='elastic'"])}


def _assemblies(name, model, U, U_ref, out):
    from femmelan.model import assembly, kernels

    n, kd1 = U.size, model.stiffness_band.shape[1]
    for with_band in (True, False):
        res, band, b, kc = np.zeros(n), np.zeros((n, kd1)), np.zeros((2, n)), np.zeros(2)
        assembly.add_nonlinear(U, model.slots, res, band, b, kc, with_band)
        out.update({f"{name}_{with_band}_res": res, f"{name}_{with_band}_band": band, f"{name}_{with_band}_b": b})
    geo, H, ell, kc_cable = model.slots[0][:4]
    out[f"{name}_energy"] = np.array(kernels.cable_energy(U, geo, H, ell, kc_cable))
    out[f"{name}_lengths"] = np.array(kernels.cable_lengths(U, geo, ell))
    dg = np.zeros(n)
    assembly.add_nonlinear_discrete_gradient(U_ref, U, model.slots, dg)
    out[f"{name}_dg"] = dg


def dump(path: str, steps: int = 120, dt: float = 0.01) -> None:
    from femmelan.case import load_case
    from femmelan.integrators import get_scheme, initial_state
    from femmelan.runners import build_model

    out = {}
    for name, (case_path, sets) in CASES.items():
        case = load_case(case_path, sets + [f"time.dt={dt}"])
        model = build_model(case)
        state = initial_state(model, *case.initial.dof_vectors(model.space))
        stepper = get_scheme("newmark").prepare(model, dt)
        for _ in range(steps):
            state = stepper.step(state)
        U = state.U.copy()
        kick = 0.3 * np.abs(U).max() * np.random.default_rng(0).standard_normal(U.size)
        for k, Uk in enumerate((U, U + kick)):
            _assemblies(f"{name}_{k}", model, Uk, U, out)
        out[f"{name}_state"] = U
    np.savez(path, **out)
    print(f"{path}: {len(out)} arrays")


def compare(a_path: str, b_path: str) -> int:
    a, b = np.load(a_path), np.load(b_path)
    differ = [k for k in a.files if k not in b.files or not np.array_equal(a[k], b[k])]
    for k in differ:
        detail = "missing" if k not in b.files else f"largest difference {np.max(np.abs(a[k] - b[k])):.3g}"
        print(f"{k}: {detail}")
    print(f"{len(a.files) - len(differ)} of {len(a.files)} arrays identical")
    return 1 if differ else 0


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    sub = parser.add_subparsers(dest="command", required=True)
    sub.add_parser("dump").add_argument("path")
    c = sub.add_parser("compare")
    c.add_argument("a")
    c.add_argument("b")
    args = parser.parse_args()
    if args.command == "dump":
        dump(args.path)
        return 0
    return compare(args.a, args.b)


if __name__ == "__main__":
    sys.exit(main())
