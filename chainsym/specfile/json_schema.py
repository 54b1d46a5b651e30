"""A JSON Schema (draft 2020-12) of the chainsym/1 spec format, for editors and validators.

``chainsym schema`` prints it; a spec that starts with the line
``# yaml-language-server: $schema=chainsym-spec.schema.json`` gets completion and checks in
editors that speak the YAML language server (docs/spec.md). The schema describes the shape
of a spec (keys, types, choices, simple bounds); the loader remains the judge of everything
the schema cannot say (expressions, dimensions that depend on the model, reachability,
transversality). Every key list and choice below is read from the loader's own constants,
and the tests check every mapping and choice the loader reads in the bundled specs and the
bad-spec catalogue against this schema, so the two cannot drift apart unnoticed.
"""

from __future__ import annotations

from typing import Any

from ..model.vocabulary import LAWS
from .schema import FORMAT, _OPTIONAL_TOP_KEYS, _SPEC_NAME_RE, _TOP_KEYS
from .schema_agents import _AGENT_NAME_RE, FORMATION_KINDS, MAX_AGENTS
from .schema_graph import GRAPH_KINDS
from .schema_model import _FORM_A_KEYS, _FORM_A_REQUIRED, IDENT_RE, MAX_N
from .schema_network import NETWORK_KEYS
from .schema_run import _CONTROLLER_KEYS, INITIAL_VELOCITIES, METHODS

DIALECT = "https://json-schema.org/draft/2020-12/schema"
#: The file name docs/spec.md suggests for the printed schema.
FILE_NAME = "chainsym-spec.schema.json"

_NULL = {"type": "null"}


def _opt(schema: dict) -> dict:
    """An optional field: a field given as null counts as left out."""
    return {"anyOf": [schema, _NULL]}


def _ref(name: str) -> dict:
    return {"$ref": f"#/$defs/{name}"}


def _obj(required: list[str], properties: dict[str, dict], description: str = "",
         **extra: Any) -> dict:
    """A closed mapping: unknown keys are errors, as in the loader; optional properties
    (those not in ``required``) also accept null."""
    out: dict[str, Any] = {"type": "object"}
    if description:
        out["description"] = description
    out["properties"] = {k: (v if k in required else _opt(v)) for k, v in properties.items()}
    if required:
        out["required"] = list(required)
    out["additionalProperties"] = False
    out.update(extra)
    return out


def _numbers(**bounds: float) -> dict:
    return {"type": "array", "items": {"type": "number", **bounds}, "minItems": 1}


def _defs() -> dict[str, dict]:
    """The schema's $defs: shared pieces, then the model, team, run and plant parts (in the
    order ``chainsym schema`` has always printed them)."""
    ident = {"type": "string", "pattern": f"^{IDENT_RE.pattern}$"}
    expr = {"description": "an expression (docs/spec.md, Expressions): a string such as "
            "\"u1*cos(theta)\" or a plain number", "type": ["string", "number"]}
    interval = {"type": "array", "items": {"type": "number"}, "minItems": 2, "maxItems": 2,
                "description": "[lo, hi]"}
    per_param = {"type": "array", "items": {"type": "number"}, "minItems": 1}
    form_a, form_b = _model_defs(ident)
    signal = _obj(["expr", "bound"], {"expr": _ref("expr"), "bound": _ref("expr")})
    team = _team_defs(per_param)
    run = _run_defs(per_param)
    return {"expr": expr, "interval": interval, "signal": signal, "eps": run["eps"],
            "model_form_a": form_a, "model_form_b": form_b, **team,
            "controller": run["controller"], "simulation": run["simulation"],
            "network": run["network"], "plant": _plant_def()}


def _model_defs(ident: dict) -> tuple[dict, dict]:
    """model: form A (a physical robot) and form B (a chained system)."""
    matrix2 = {"type": "array", "minItems": 2, "maxItems": 2,
               "items": {"type": "array", "minItems": 2, "maxItems": 2, "items": _ref("expr")}}
    dynamics = _obj(["mass_matrix", "input_matrix"], {
        "mass_matrix": matrix2, "input_matrix": matrix2, "coriolis_matrix": matrix2,
        "gravity": {"type": "array", "minItems": 2, "maxItems": 2, "items": _ref("expr")},
        "disturbance_bound": _ref("expr"),
        "disturbance_force": {"type": "array", "minItems": 2, "maxItems": 2,
                              "items": _ref("expr")},
    }, "M(q) u' + C(q, u) u + G(q) = B(q) tau + d")
    limits = {"type": "object", "additionalProperties": _ref("interval")}
    form_a_props = {
        "parameters": {"type": "object", "additionalProperties": {"type": "number"},
                       "propertyNames": ident, "description": "physical constants"},
        "inertia_parameters": {"type": "array", "items": ident, "minItems": 1},
        "configuration": {"type": "array", "items": ident, "minItems": 1},
        "velocities": {"type": "array", "items": ident, "minItems": 2, "maxItems": 2},
        "inputs": {"type": "array", "items": ident, "minItems": 2, "maxItems": 2},
        "disturbances": {"type": "object", "additionalProperties": _ref("signal"),
                         "propertyNames": ident},
        "kinematics": {"type": "object", "additionalProperties": _ref("expr"),
                       "description": "configuration name -> its rate q'"},
        "dynamics": dynamics,
        "chained": _obj(["state", "input"], {
            "state": {"type": "array", "items": _ref("expr"), "minItems": 3,
                      "maxItems": MAX_N},
            "input": {"type": "array", "items": _ref("expr"), "minItems": 2, "maxItems": 2},
        }),
        "domain": {"type": "object", "additionalProperties": _ref("interval")},
        "input_limits": limits,
        "velocity_limits": limits,
        "position": {"type": "array", "items": ident, "minItems": 2, "maxItems": 2,
                     "description": "the planar position (m), e.g. [X, Y]"},
        "heading": {**ident, "description": "the heading (rad), e.g. theta"},
    }
    assert set(form_a_props) == set(_FORM_A_KEYS)
    form_a = _obj(list(_FORM_A_REQUIRED), form_a_props, "form A: a physical robot")
    form_b = _obj(["chained_form"], {
        "chained_form": _obj(["n"], {
            "n": {"type": "integer", "minimum": 3, "maximum": MAX_N},
            "uncertainty": {"type": "object", "additionalProperties": _ref("signal"),
                            "propertyNames": {"pattern": "^x[1-9][0-9]*$"}},
            "parameters": {"type": "object", "additionalProperties": {"type": "number"}},
        }),
        "domain": {"type": "object", "additionalProperties": _ref("interval")},
    }, "form B: a system already in chained form")
    return form_a, form_b


def _team_defs(per_param: dict) -> dict[str, dict]:
    """agent, team, graph, schedule_entry and leader."""
    weight = {"type": "number", "exclusiveMinimum": 0}
    edge = {"type": "array", "minItems": 2, "maxItems": 3,
            "prefixItems": [{"type": "string"}, {"type": "string"}, weight],
            "description": "[from, to] or [from, to, weight]"}
    graph_props = {
        "directed": {"type": "boolean"},
        "edges": {"type": "array", "items": edge},
        "kind": {"enum": list(GRAPH_KINDS)},
        "degree": {"type": "integer", "minimum": 1},
        "seed": {"type": "integer", "minimum": 0},
        "leader": {"type": "object", "minProperties": 1, "additionalProperties": weight,
                   "description": "agent name -> weight > 0: the agents that hear the leader"},
    }
    one_of_edges_kind = {"oneOf": [{"required": ["edges"], "not": {"required": ["kind"]}},
                                   {"required": ["kind"], "not": {"required": ["edges"]}}]}
    agent = _obj(["name"], {
        "name": {"type": "string", "pattern": f"^{_AGENT_NAME_RE.pattern}$"},
        "q0": _numbers(), "x0": _numbers(),
        "parameters": {"type": "object", "additionalProperties": {"type": "number"}},
        "eps": _ref("eps"),
        "beta0": {"type": "array", "items": {"type": "number"}},
        "offset": {"type": "array", "items": {"type": "number"}},
        "a_hat0": per_param, "a_bar": per_param,
    }, "one robot", oneOf=[{"required": ["q0"]}, {"required": ["x0"]}])
    team = {
        "type": "object",
        "description": "a list of agents, or a count with random initial states",
        "properties": {
            "agents": {"type": "array", "items": _ref("agent"), "minItems": 1,
                       "maxItems": MAX_AGENTS},
            "count": {"type": "integer", "minimum": 1, "maximum": MAX_AGENTS},
            "initial": _obj(["seed", "box"], {
                "seed": {"type": "integer", "minimum": 0},
                "box": {"type": "array", "items": _ref("interval"), "minItems": 1}}),
            "formation": _opt(_obj(["kind", "spacing"], {
                "kind": {"enum": list(FORMATION_KINDS)},
                "spacing": {"type": "number", "exclusiveMinimum": 0}})),
            "safety_distance": _opt({"type": "number", "exclusiveMinimum": 0}),
        },
        "additionalProperties": False,
        "oneOf": [{"required": ["agents"], "not": {"anyOf": [{"required": ["count"]},
                                                            {"required": ["initial"]}]}},
                  {"required": ["count", "initial"], "not": {"required": ["agents"]}}],
    }
    graph = _obj(["leader"], graph_props, "the communication graph", **one_of_edges_kind)
    entry = _obj(["leader", "t"], {**graph_props,
                                   "t": {"type": "number", "exclusiveMinimum": 0}},
                 "a graph in force from time t on", **one_of_edges_kind)
    leader = _obj(["velocities"], {
        "q0": _numbers(), "x0": _numbers(),
        "velocities": {"type": "object", "additionalProperties": _ref("expr"),
                       "minProperties": 2, "maxProperties": 2,
                       "description": "the model's velocity names (form A) or v1, v2 "
                                      "(form B) -> expressions in t"},
    }, "the leader", oneOf=[{"required": ["q0"]}, {"required": ["x0"]}])
    return {"agent": agent, "team": team, "graph": graph, "schedule_entry": entry,
            "leader": leader}


def _run_defs(per_param: dict) -> dict[str, dict]:
    """controller, simulation, network and eps."""
    auto = {"const": "auto"}
    controller_props = {
        "law": {"enum": list(LAWS)},
        "eps": _ref("eps"),
        "gamma": {"anyOf": [auto, {"type": "array", "items": _ref("expr")}]},
        "delta": {"anyOf": [auto, {"type": "array", "items": {"type": "number",
                                                               "minimum": 0}}]},
        "smoothing": _obj([], {"decay": {"type": "number", "minimum": 0},
                               "floor": {"type": "number", "minimum": 0}}),
        "K": {"type": "array", "items": {"type": "number", "exclusiveMinimum": 0},
              "minItems": 2, "maxItems": 2},
        "Gamma": {"type": "array", "items": {"type": "number", "exclusiveMinimum": 0},
                  "minItems": 1},
        "a_hat0": per_param, "a_bar": per_param,
        "gamma_a": {"type": "number", "minimum": 0},
        "boundary_layer": {"type": "number", "minimum": 0},
    }
    assert set(controller_props) == set(_CONTROLLER_KEYS)
    controller = _obj(["law"], controller_props, "the control law and its gains")
    simulation = _obj(["t_final", "dt"], {
        "t_final": {"type": "number", "exclusiveMinimum": 0, "description": "s"},
        "dt": {"type": "number", "exclusiveMinimum": 0,
               "description": "the fixed step (s); must divide t_final"},
        "method": {"enum": list(METHODS)},
        "record_every": {"type": "integer", "minimum": 1},
        "initial_velocity": {"enum": list(INITIAL_VELOCITIES)},
    })
    network_props = {
        "delay": {"type": "number", "minimum": 0, "description": "s, whole steps of dt"},
        "loss": {"type": "number", "minimum": 0, "maximum": 1},
        "noise": {"type": "number", "minimum": 0},
        "seed": {"type": "integer", "minimum": 0, "maximum": 2 ** 63 - 1},
        "schedule": {"type": "array", "items": _ref("schedule_entry"), "minItems": 1},
    }
    assert set(network_props) == set(NETWORK_KEYS)
    network = _obj([], network_props, "delay, loss, noise and a switching schedule")
    eps = {"anyOf": [{"type": "number", "exclusiveMinimum": 0},
                     {"type": "array", "items": {"type": "number", "exclusiveMinimum": 0},
                      "minItems": 1}],
           "description": "n = 3: a number > 0; n > 3: a list of n - 2 increasing numbers"}
    return {"controller": controller, "simulation": simulation, "network": network,
            "eps": eps}


def _plant_def() -> dict:
    """plant: the physics engine of chainsym cosim."""
    mujoco = _obj([], {
        "friction": {"type": "number", "exclusiveMinimum": 0,
                     "description": "wheel-ground sliding friction coefficient (0.8)"},
        "model": {"type": "string", "minLength": 1,
                  "description": "your own MJCF file, relative to the spec's folder"},
        "substeps": {"type": "integer", "minimum": 1, "maximum": 1000,
                     "description": "MuJoCo steps per control period (2)"},
    }, "MuJoCo, for chainsym cosim")
    plant = _obj([], {"mujoco": mujoco}, "the physics engine chainsym cosim runs the fleet on")
    return plant


def spec_schema() -> dict:
    """The JSON Schema of the chainsym/1 spec format (a new dict on every call)."""
    top = {
        "format": {"const": FORMAT},
        "name": {"type": "string", "pattern": f"^{_SPEC_NAME_RE.pattern}$",
                 "description": "names the generated files and the results folder"},
        "description": {"type": "string"},
        "model": {"oneOf": [_ref("model_form_a"), _ref("model_form_b")]},
        "team": _ref("team"), "graph": _ref("graph"), "leader": _ref("leader"),
        "controller": _ref("controller"), "simulation": _ref("simulation"),
        "network": _ref("network"), "plant": _ref("plant"),
    }
    keys = set(_TOP_KEYS) | set(_OPTIONAL_TOP_KEYS)
    assert set(top) == keys, sorted(keys ^ set(top))
    required = [k for k in _TOP_KEYS if k not in _OPTIONAL_TOP_KEYS]
    body = _obj(required, top)
    return {"$schema": DIALECT, "$id": "urn:chainsym:spec:" + FORMAT.replace("/", ":"),
            "title": f"chainsym spec ({FORMAT})",
            "description": "A chainsym robot model and scenario (docs/spec.md). The loader "
                           "(chainsym check) also checks what a schema cannot: expressions, "
                           "dimensions, the graph's reach, transversality.",
            **body, "$defs": _defs()}
