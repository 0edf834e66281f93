"""Command line of the shape-estimation layer: ``gpisp demo`` and ``gpisp fit``.

The installed ``gpisp`` script is :mod:`optimisation.cli`, which adds ``gpisp explore``
(the planner lives in ``optimisation``, above this package).

Each command enables float64 (it is an entry point; the library never does) and
writes its outputs into a fresh folder, file by file through temporary names,
so an interrupted run leaves no half-written file.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

__all__ = ["build_parser", "main", "run"]


def _setup_jax():
    os.environ.setdefault("XLA_FLAGS", "--xla_cpu_use_fusion_emitters=false")
    import jax

    jax.config.update("jax_enable_x64", True)
    return jax


def _write_json(path: Path, data) -> None:
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(json.dumps(data, indent=2, default=float))
    tmp.replace(path)


def _fit_from_args(args, points, normals, point_noise=None, normal_noise=None):
    from gpjax_isp import GPISP

    return GPISP.fit(
        points, normals, width=args.width, bias=args.bias, prior_variance=args.prior_variance,
        point_noise=point_noise if point_noise is not None else args.point_noise,
        normal_noise=normal_noise if normal_noise is not None else args.normal_noise,
    )


def _summarise(model, extra=None) -> dict:
    import numpy as np

    summary = {
        "dimension": model.dim,
        "observations": int(model.count),
        "with_normals": int(np.asarray(model.mask[: int(model.count), 1:]).any(axis=1).sum()),
        "width": float(model.width),
        "bias": float(model.bias),
        "prior_variance": float(model.prior_variance),
        "point_noise_default": float(model.default_point_noise),
        "normal_noise_default": float(model.default_normal_noise),
    }
    summary.update(extra or {})
    return summary


def _surface_outputs(model, out: Path, resolution: int, stem: str, observations=True) -> dict:
    """Mesh (3-D) or contour plot (2-D) with variance, and omega' (mean variance on the
    estimated surface)."""
    import numpy as np

    from gpjax_isp import surface

    if model.dim == 2:
        contours = surface.contours_2d(model, resolution=max(resolution, 100))
        surface.plot_2d(model, out / f"{stem}.png", contours=contours)
        zero = [c for c in contours.zero] if hasattr(contours, "zero") else []
        pts = np.concatenate(zero) if zero else np.zeros((0, 2))
        omega_prime = float(np.mean(np.asarray(model.variance(pts)))) if len(pts) else float("nan")
        return {"png": f"{stem}.png", "omega_prime": omega_prime}
    mesh = surface.marching_cubes(model, resolution=resolution)
    files = {}
    for suffix in (".ply", ".glb", ".obj"):
        surface.export_mesh(mesh, out / f"{stem}{suffix}")
        files[suffix[1:]] = f"{stem}{suffix}"
    surface.render_mesh_png(mesh, out / f"{stem}.png", observations=model if observations else None)
    files["png"] = f"{stem}.png"
    return {"files": files, "vertices": int(len(mesh.vertices)), "faces": int(len(mesh.faces)),
            "omega_prime": float(np.mean(mesh.variance))}


def cmd_fit(args) -> int:
    _setup_jax()
    from gpjax_isp.contacts_io import load_contacts

    contacts = load_contacts(args.contacts)  # raises naming the line before anything is written
    model = _fit_from_args(args, contacts.points, contacts.normals, contacts.point_noise, contacts.normal_noise)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    result = _surface_outputs(model, out, args.resolution, "belief")
    _write_json(out / "summary.json", _summarise(model, {"source": str(args.contacts), **result}))
    print(f"fitted {int(model.count)} contacts in {model.dim}-D; wrote {out}")
    return 0


def cmd_demo(args) -> int:
    _setup_jax()
    import numpy as np

    from gpjax_isp import demo

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    truth = demo.default_object()
    points, normals = demo.sample_contacts(truth, args.contacts, seed=args.seed)
    model = _fit_from_args(args, points, normals)
    result = _surface_outputs(model, out, args.resolution, "belief")
    from gpjax_isp import measures

    bounds = demo.default_bounds()
    sim = measures.similarity(model, truth, bounds, args.resolution)
    extra = {"object": "finite cylinder r=4 cm, h=12 cm (embedded default)", "contacts": args.contacts,
             "seed": args.seed, "similarity": float(sim.similarity), "error_eps": float(sim.error), **result}
    _write_json(out / "summary.json", _summarise(model, extra))
    np.savetxt(out / "contacts.csv", np.concatenate([points, normals], 1), delimiter=",",
               header="x,y,z,nx,ny,nz", comments="")
    print(f"demo: {args.contacts} contacts on the default object, similarity {float(sim.similarity):.3f}; "
          f"wrote {out}")
    return 0


def _add_fit_flags(p):
    p.add_argument("--width", type=float, default=None, help="covariance width (default: extent / 3)")
    p.add_argument("--bias", type=float, default=None, help="prior mean far from data (default: extent / 3)")
    p.add_argument("--prior-variance", type=float, default=None, help="default: bias^2")
    p.add_argument("--point-noise", type=float, default=None, help="value noise variance (default (0.03 bias)^2)")
    p.add_argument("--normal-noise", type=float, default=None, help="normal noise variance (default 0.01)")
    p.add_argument("--resolution", type=int, default=64, help="grid points per axis for the surface")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="gpisp", description="GP implicit surface potentials")
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("fit", help="fit a GPISP to a contact file and write mesh, PNG and summary")
    p.add_argument("contacts", help=".csv, .txt or .npz contact file (columns in the README)")
    p.add_argument("--out", required=True, help="output folder")
    _add_fit_flags(p)
    p.set_defaults(func=cmd_fit)
    p = sub.add_parser("demo", help="fit contacts on the embedded default object; mesh, PNG, summary")
    p.add_argument("--out", default="gpisp_demo")
    p.add_argument("--contacts", type=int, default=30)
    p.add_argument("--seed", type=int, default=0)
    _add_fit_flags(p)
    p.set_defaults(func=cmd_demo)
    return parser


def run(parser: argparse.ArgumentParser, argv=None) -> int:
    """Parses and runs a command; a ValueError becomes a message and exit code 2."""
    args = parser.parse_args(argv)
    try:
        return args.func(args)
    except ValueError as err:
        print(f"gpisp {args.command}: error: {err}", file=sys.stderr)
        return 2


def main(argv=None) -> int:
    return run(build_parser(), argv)


if __name__ == "__main__":
    sys.exit(main())
