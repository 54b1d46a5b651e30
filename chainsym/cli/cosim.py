"""``chainsym cosim``: the fleet on MuJoCo, driven by the Controller (chainsym/cosim)."""

from __future__ import annotations

import sys
from pathlib import Path

from .common import load


def add_parser(sub, sub_fn, spec_help: str, dbg, laws) -> None:
    cs = sub_fn(sub, "cosim", "run the fleet as MuJoCo bodies driven by the generated "
                "controller at the spec's dt; a results folder like simulate's with the "
                "tracking against chainsym's own plant, torques and measured slip",
                ["chainsym cosim specs/paper-unicycle.yaml --plant mujoco --law adaptive "
                 "--t-final 2",
                 "chainsym animate results/paper-unicycle/adaptive-mujoco"], dbg)
    cs.add_argument("spec", help=spec_help)
    cs.add_argument("--plant", choices=["mujoco"], default="mujoco",
                    help="the physics engine (plant.mujoco in the spec sets it up)")
    cs.add_argument("--law", choices=laws, help="control law (default: the spec's "
                    "controller.law; the MuJoCo robots take torques: adaptive or robust)")
    cs.add_argument("--t-final", type=float, dest="t_final", metavar="SECONDS",
                    help="length of the run in s (default: the spec's simulation.t_final)")
    cs.add_argument("--record-every", type=int, dest="record_every", metavar="N",
                    help="record one sample every N periods (default: the spec's "
                         "simulation.record_every)")
    cs.add_argument("--out", help="results folder (default: results/<spec>/<law>-mujoco)")
    cs.add_argument("--no-plots", action="store_true", help="write no PNG plots")
    cs.set_defaults(func=cmd_cosim, dt=None)


def cmd_cosim(args) -> int:
    from ..cosim import cosim
    from .build import build_artifact
    from .run import _overrides
    spec = load(args.spec)
    spec = _overrides(spec, args)
    law = args.law or spec.controller.law
    from ..cosim.plant import check_supported, import_mujoco
    from ..model.vocabulary import has_dynamics, require_law
    require_law(spec.form, law, "--law", has_dynamics(spec.model))
    check_supported(spec, law)
    import_mujoco()
    art = build_artifact(spec, "compiled")
    out = Path(args.out) if args.out else Path("results") / spec.name / f"{law}-mujoco"
    r = cosim(spec, law, out, artifact=art, plots=not args.no_plots)
    c = r["summary"]["cosim"]
    for text in c["assumptions_failed"]:
        print(f"warning: {text}", file=sys.stderr)
    e = c["x_error"]
    print(f"wrote {r['folder']}: {c['engine']}, friction {c['friction']:g}; largest chained "
          f"error {e['initial']:.3g} -> {e['final']:.3g} on MuJoCo ({e['final_reference']:.3g}"
          f" on chainsym's plant); {'tracks' if c['tracks'] else 'does not track'}")
    return 0 if c["complete"] else 3
