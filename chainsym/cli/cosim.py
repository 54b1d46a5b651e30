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
    cs.add_argument("--plant", choices=["mujoco", "model"], default="mujoco",
                    help="mujoco: the physics engine (plant.mujoco in the spec sets it up); "
                         "model: chainsym's own model of the robot through the same loop "
                         "(the zero-order hold's effect alone)")
    cs.add_argument("--law", choices=laws, help="control law (default: the spec's "
                    "controller.law; the MuJoCo robots take torques: adaptive or robust)")
    cs.add_argument("--t-final", type=float, dest="t_final", metavar="SECONDS",
                    help="length of the run in s (default: the spec's simulation.t_final)")
    cs.add_argument("--dt", type=float, metavar="SECONDS",
                    help="the control period in s (default: the spec's simulation.dt); the "
                         "reference run of chainsym's plant uses it too")
    cs.add_argument("--set", action="append", default=[], metavar="PATH=VALUE",
                    dest="values", help="change the spec before the run (dotted path, value "
                    "as YAML; repeatable), e.g. --set controller.eps=1.0")
    cs.add_argument("--record-every", type=int, dest="record_every", metavar="N",
                    help="record one sample every N periods (default: the spec's "
                         "simulation.record_every)")
    cs.add_argument("--out", help="results folder (default: results/<spec>/<law>-mujoco)")
    cs.add_argument("--no-plots", action="store_true", help="write no PNG plots")
    cs.set_defaults(func=cmd_cosim)


def _with_values(spec, values: list[str]):
    """The spec with each --set PATH=VALUE (VALUE read as YAML) applied."""
    import yaml
    from ..errors import SpecError
    edits = {}
    for item in values:
        path, eq, text = item.partition("=")
        if not eq or not path.strip():
            raise SpecError("--set", f"expected PATH=VALUE, got '{item}'",
                            "give e.g. --set controller.eps=1.0")
        try:
            edits[path.strip()] = yaml.safe_load(text)
        except yaml.YAMLError:
            raise SpecError("--set", f"{path}: the value '{text}' is not YAML",
                            "quote it, e.g. --set 'team.agents.r1.q0=[0, 0, 0]'") from None
    return spec.with_values(edits) if edits else spec


def cmd_cosim(args) -> int:
    from ..cosim import cosim
    from .build import build_artifact
    from .run import _overrides
    spec = _with_values(load(args.spec), args.values)
    spec = _overrides(spec, args)
    law = args.law or spec.controller.law
    from ..cosim.plant import check_supported, import_mujoco
    from ..model.vocabulary import has_dynamics, require_law
    require_law(spec.form, law, "--law", has_dynamics(spec.model))
    check_supported(spec, law)
    if args.plant == "mujoco":
        import_mujoco()
    art = build_artifact(spec, "compiled")
    out = (Path(args.out) if args.out else
           Path("results") / spec.name / f"{law}-{args.plant}")
    r = cosim(spec, law, out, artifact=art, plots=not args.no_plots, plant=args.plant)
    c = r["summary"]["cosim"]
    for text in c["assumptions_failed"]:
        print(f"warning: {text}", file=sys.stderr)
    e, z = c["x_error"], c["z_error"]
    if e["initial"] is None:
        print(f"wrote {r['folder']}: {c['engine']}: nothing recorded", file=sys.stderr)
        return 3
    print(f"wrote {r['folder']}: {c['engine']}, friction {c['friction']:g}; largest chained "
          f"error {e['initial']:.3g} -> {e['final']:.3g} ({e['final_reference']:.3g} on "
          f"chainsym's plant), z - x_d {z['initial']:.3g} -> {z['final']:.3g} "
          f"({z['final_reference']:.3g}); {'tracks' if c['tracks'] else 'does not track'}")
    return 0 if c["complete"] else 3
