"""The optional ``plant`` block: the physics engine ``chainsym cosim`` runs the fleet on
(docs/spec.md, "plant"). Today one engine, MuJoCo:

    plant:
      mujoco:
        friction: 0.8        # wheel-ground sliding friction coefficient (> 0), default 0.8
        model: robot.xml     # your own MJCF (relative to the spec's folder), optional
        substeps: 2          # MuJoCo steps per control period (>= 1), default 2
"""

from __future__ import annotations

from typing import Any

from ..model.spec import MujocoPlant, Plant


class PlantReader:
    def plant(self, value: Any, path: str) -> Plant:
        top = self.mapping(value, path, optional=("mujoco",))
        mj = top.get("mujoco")
        if mj is None:
            return Plant(None)
        p = f"{path}.mujoco"
        d = self.mapping(mj, p, optional=("friction", "model", "substeps"))
        friction = (0.8 if d.get("friction") is None
                    else self.number(d["friction"], f"{p}.friction", positive=True))
        model = None if d.get("model") is None else self.string(d["model"], f"{p}.model")
        if model is not None and not model.strip():
            raise self.error(f"{p}.model", "empty file name",
                             "give the MJCF file, e.g. model: robot.xml, or leave it out")
        sub = (2 if d.get("substeps") is None
               else self.integer(d["substeps"], f"{p}.substeps", minimum=1, maximum=1000))
        return Plant(MujocoPlant(float(friction), model, int(sub)))
