"""The MuJoCo plant of ``chainsym cosim``: the model (bundled template or the user's MJCF),
the measurements q, u the Controller takes and the torques it gives.

What a model must hold for every robot NAME of the team (the bundled template does):

* a body NAME with a free joint: its pose gives q = (X, Y, theta) (theta the yaw, unwrapped
  over the run) and its velocity u = (u1, u2): the forward speed along the heading and the
  yaw rate;
* actuators NAME_tau1 and NAME_tau2 taking the torques (N m) of model.inputs in order;
* optional hinge joints NAME_wheel_r and NAME_wheel_l (the wheels at y = -L and +L of the
  body frame): with them the longitudinal slip R omega - (u1 +- L u2) is measured.

chainsym sets each robot's free joint from team.agents[j].q0 (height kept from the model)
and the initial velocities (initial_velocity: matched) before the first step.
"""

from __future__ import annotations

import math
from pathlib import Path
from string import Template

import numpy as np

from ..errors import BuildError, SpecError

HERE = Path(__file__).resolve().parent
WHEEL_MASS_FRACTION = 0.01      # each wheel's share of the robot's mass in the template
GRAVITY = 9.81
COM_HEIGHT = 0.0                # m: the chassis' centre of mass above the floor (diffdrive.xml)
CASTER_GAP = 0.002               # m between a caster and the floor at rest
SOLREF = 0.002                  # s: the contacts' time constant (at least 4 MuJoCo steps)


def import_mujoco():
    import os
    # off-screen rendering of the frame without a display (render() copes without it)
    os.environ.setdefault("MUJOCO_GL", "egl")
    try:
        import mujoco
    except ImportError as exc:
        raise BuildError(f"chainsym cosim needs MuJoCo, which does not import here ({exc})",
                         "install it: pip install 'chainsym[cosim]' (or pip install "
                         "mujoco)") from None
    # MuJoCo's own warnings (e.g. an unstable state) would print and append to
    # MUJOCO_LOG.TXT in the working folder; chainsym reports them in the summary instead
    if hasattr(mujoco, "set_mju_user_warning"):
        mujoco.set_mju_user_warning(_warned.append)
    return mujoco


#: MuJoCo's warning texts of this process, newest last
_warned: list[str] = []


def _param(spec, j: int, name: str) -> float:
    names = [p for p, _ in spec.model.parameters]
    return float(spec.agents.parameters[j, names.index(name)])


def check_supported(spec, law: str) -> None:
    """SpecError for a spec or law the MuJoCo plant cannot run."""
    model = spec.model
    if not spec.is_form_a or model.nq != 3:
        raise SpecError("plant.mujoco", f"chainsym cosim runs planar robots with the "
                        f"configuration (X, Y, theta); spec '{spec.name}' has "
                        f"{model.configuration if spec.is_form_a else 'form B'}",
                        "use a form-A spec of a wheeled robot such as "
                        "specs/paper-unicycle.yaml")
    if law == "kinematic":
        raise SpecError("--law", "the MuJoCo robots are torque-driven; the kinematic law "
                        "gives velocities", "give --law adaptive or --law robust")
    given = spec.plant.mujoco.model if spec.plant and spec.plant.mujoco else None
    names = {p for p, _ in model.parameters}
    if given is None and not {"m", "I", "R", "L"} <= names:
        raise SpecError("model.parameters", "the bundled MuJoCo template needs the "
                        "parameters m, I, R, L (mass, yaw inertia, wheel radius, half axle)",
                        "name them so, or give your own MJCF as plant.mujoco.model")


def settings(spec):
    from ..model.spec import MujocoPlant
    return spec.plant.mujoco if spec.plant and spec.plant.mujoco else MujocoPlant()


def template_xml(spec, q0: np.ndarray, timestep: float) -> str:
    """The bundled model of the team: one diffdrive.xml body per robot."""
    st = settings(spec)
    body = Template((HERE / "diffdrive.xml").read_text().split("-->", 1)[1])
    robots, acts = [], []
    colours = ["0.20 0.45 0.80 1", "0.85 0.40 0.15 1", "0.20 0.65 0.30 1",
               "0.70 0.20 0.60 1", "0.55 0.55 0.15 1"]
    span = float(np.abs(q0[:, :2]).max()) if q0.size else 1.0
    # model.input_limits are the motors' ranges
    lim = {i: (lo, hi) for i, lo, hi in (spec.model.input_limits or ())}
    rng = [f' ctrllimited="true" ctrlrange="{lim[k][0]:g} {lim[k][1]:g}"' if k in lim else ""
           for k in range(2)]
    for j, name in enumerate(spec.agents.names):
        m, I = _param(spec, j, "m"), _param(spec, j, "I")
        R, L = _param(spec, j, "R"), _param(spec, j, "L")
        mw = WHEEL_MASS_FRACTION * m
        iw = 0.5 * mw * R * R
        # the chassis carries the rest so that the robot's mass and yaw inertia are m, I
        mc, izz = m - 2 * mw, I - 2 * mw * L * L - 2 * iw
        if izz <= 0:
            raise SpecError("team.agents", f"{name}: the yaw inertia I = {I:g} is too small "
                            f"for wheels at L = {L:g}", "raise I or give your own MJCF")
        rc = 0.4 * R
        robots.append(body.substitute(
            name=name, x=q0[j, 0], y=q0[j, 1], z=R, yaw_deg=math.degrees(q0[j, 2]),
            mass=mc, comz=COM_HEIGHT - R, ixx=izz / 2, iyy=izz / 2, izz=izz, R=R, L=L,
            mw=mw, iw=iw,
            bx=0.6 * L, by=0.8 * L, bz=0.3 * R, rc=rc, cx=0.5 * L, cz=-(R - rc) + CASTER_GAP,
            ww=0.15 * R, mu=st.friction, rgba=colours[j % len(colours)]))
        acts += [f'    <motor name="{name}_tau{k + 1}" joint="{name}_wheel_{side}" gear="1"'
                 f'{rng[k]}/>' for k, side in enumerate("rl")]
    world = Template((HERE / "world.xml").read_text())
    # contacts as stiff as the step allows (MuJoCo wants solref >= 2 timesteps)
    return world.substitute(spec=spec.name, mu=st.friction, timestep=timestep,
                            solref=max(4 * timestep, SOLREF),
                            half=max(5.0, 3 * span + 5.0), robots="\n".join(robots),
                            actuators="\n".join(acts))


class MujocoFleet:
    """The fleet in MuJoCo: ``measure()`` -> (q, u), ``apply(tau)``, ``advance()`` one
    control period, ``slip()`` the measured slip, ``torques()`` what the actuators gave."""

    def __init__(self, spec, q0: np.ndarray, u0: np.ndarray | None, dt: float):
        mj = self.mj = import_mujoco()
        st = settings(spec)
        self.substeps = st.substeps
        self.timestep = dt / st.substeps
        if st.model is None:
            xml = template_xml(spec, q0, self.timestep)
            self.source = "bundled differential-drive template (chainsym/cosim/diffdrive.xml)"
            try:
                self.model = mj.MjModel.from_xml_string(xml)
            except ValueError as exc:
                raise BuildError(f"the MuJoCo template does not load: {exc}",
                                 "report this as a chainsym bug") from None
        else:
            base = Path(spec.source).parent if spec.source else Path(".")
            path = (base / st.model).resolve()
            self.source = str(path)
            if not path.is_file():
                raise SpecError("plant.mujoco.model", f"no such file: {path}",
                                "give the MJCF file relative to the spec's folder")
            try:
                self.model = mj.MjModel.from_xml_path(str(path))
            except ValueError as exc:
                raise SpecError("plant.mujoco.model", f"{path} does not load in MuJoCo: "
                                f"{' '.join(str(exc).split())[:200]}",
                                "fix the MJCF (see README, 'Use the controller outside "
                                "chainsym')") from None
            self.model.opt.timestep = self.timestep
        self.data = mj.MjData(self.model)
        self.names = list(spec.agents.names)
        self.R = np.array([_param(spec, j, "R") if "R" in dict(spec.model.parameters) else
                           np.nan for j in range(spec.m)])
        self.L = np.array([_param(spec, j, "L") if "L" in dict(spec.model.parameters) else
                           np.nan for j in range(spec.m)])
        self._wire(spec)
        self.place(q0, u0)

    def _id(self, kind, name: str, field: str) -> int:
        i = self.mj.mj_name2id(self.model, kind, name)
        if i < 0:
            raise SpecError("plant.mujoco.model", f"the MuJoCo model has no {field} "
                            f"'{name}'", "give each robot NAME a body NAME with a free joint and "
                            "actuators NAME_tau1, NAME_tau2 (README, 'Use the controller "
                            "outside chainsym')")
        return i

    def _wire(self, spec) -> None:
        mj, M = self.mj, self.model
        obj = mj.mjtObj
        self.body = [self._id(obj.mjOBJ_BODY, n, "body") for n in self.names]
        self.qadr, self.vadr = [], []
        for b, n in zip(self.body, self.names):
            jnt = M.body_jntadr[b]
            if jnt < 0 or M.jnt_type[jnt] != mj.mjtJoint.mjJNT_FREE:
                raise SpecError("plant.mujoco.model", f"body '{n}' has no free joint",
                                "give each robot's body a <freejoint/>")
            self.qadr.append(int(M.jnt_qposadr[jnt]))
            self.vadr.append(int(M.jnt_dofadr[jnt]))
        self.act = np.array([[self._id(obj.mjOBJ_ACTUATOR, f"{n}_tau{k}", "actuator")
                              for k in (1, 2)] for n in self.names])
        wheels = []
        for n in self.names:
            ids = [mj.mj_name2id(M, obj.mjOBJ_JOINT, f"{n}_wheel_{s}") for s in ("r", "l")]
            wheels.append([int(M.jnt_dofadr[i]) if i >= 0 else -1 for i in ids])
        self.wheel = np.array(wheels)

    def place(self, q0: np.ndarray, u0: np.ndarray | None) -> None:
        """Every robot at its pose q0 (m, 3) with velocities u0 (m, 2) (None: at rest)."""
        mj, d = self.mj, self.data
        mj.mj_resetData(self.model, d)
        for j, (a, v) in enumerate(zip(self.qadr, self.vadr)):
            X, Y, th = q0[j]
            d.qpos[a:a + 2] = X, Y
            d.qpos[a + 3:a + 7] = math.cos(th / 2), 0.0, 0.0, math.sin(th / 2)
            if u0 is not None:
                u1, u2 = u0[j]
                d.qvel[v:v + 3] = u1 * math.cos(th), u1 * math.sin(th), 0.0
                d.qvel[v + 3:v + 6] = 0.0, 0.0, u2
                for s, w in enumerate(self.wheel[j]):
                    if w >= 0 and np.isfinite(self.R[j]):
                        d.qvel[w] = (u1 + (1 if s == 0 else -1) * self.L[j] * u2) / self.R[j]
        mj.mj_forward(self.model, d)
        self.theta = np.array(q0[:, 2], dtype=float)

    def measure(self) -> tuple[np.ndarray, np.ndarray]:
        d = self.data
        m = len(self.names)
        q, u = np.zeros((m, 3)), np.zeros((m, 2))
        for j, (a, v) in enumerate(zip(self.qadr, self.vadr)):
            w, x, y, z = d.qpos[a + 3:a + 7]
            yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
            th = self.theta[j] + (yaw - self.theta[j] + math.pi) % (2 * math.pi) - math.pi
            self.theta[j] = th
            q[j] = d.qpos[a], d.qpos[a + 1], th
            vx, vy = d.qvel[v], d.qvel[v + 1]
            u[j] = vx * math.cos(th) + vy * math.sin(th), d.qvel[v + 5]
        return q, u

    def slip(self) -> np.ndarray:
        """(m, 3): the lateral velocity (m/s; the model's -P), and each wheel's longitudinal
        slip R omega - (u1 +- L u2) (m/s; nan without the wheel joints)."""
        d = self.data
        out = np.full((len(self.names), 3), np.nan)
        for j, v in enumerate(self.vadr):
            th = self.theta[j]
            vx, vy = d.qvel[v], d.qvel[v + 1]
            u1, u2 = vx * math.cos(th) + vy * math.sin(th), d.qvel[v + 5]
            out[j, 0] = -vx * math.sin(th) + vy * math.cos(th)
            for s, w in enumerate(self.wheel[j]):
                if w >= 0:
                    out[j, 1 + s] = (self.R[j] * d.qvel[w]
                                     - (u1 + (1 if s == 0 else -1) * self.L[j] * u2))
        return out

    def snapshot(self) -> tuple:
        d = self.data
        return d.time, d.qpos.copy(), d.qvel.copy(), d.act.copy(), self.theta.copy()

    def restore(self, snap: tuple) -> None:
        d = self.data
        d.time, d.qpos[:], d.qvel[:], d.act[:], self.theta = snap
        self.mj.mj_forward(self.model, d)

    def apply(self, tau: np.ndarray) -> None:
        self.data.ctrl[self.act.ravel()] = np.asarray(tau, dtype=float).ravel()

    def torques(self) -> np.ndarray:
        return np.asarray(self.data.actuator_force)[self.act]

    def advance(self) -> bool:
        """One control period; False when MuJoCo found its state unstable (it then resets
        the state, which must not be taken for the fleet's)."""
        bad = self.mj.mjtWarning.mjWARN_BADQACC
        for _ in range(self.substeps):
            self.mj.mj_step(self.model, self.data)
            if self.data.warning[bad].number > 0:
                return False
        return True

    def render(self, path: Path, width: int = 960, height: int = 720) -> Path | None:
        """A PNG of the current scene seen from above at an angle (None without an OpenGL
        context: MUJOCO_GL=egl or osmesa)."""
        mj = self.mj
        try:
            r = mj.Renderer(self.model, height=height, width=width)
        except Exception:                                # no GL context on this machine
            return None
        cam = mj.MjvCamera()
        pos = np.array([self.data.xpos[b] for b in self.body])
        cam.lookat[:] = [*pos[:, :2].mean(axis=0), 0.0]
        cam.distance = max(2.5, 2.2 * float(np.ptp(pos[:, :2], axis=0).max()) + 1.0)
        cam.elevation, cam.azimuth = -55.0, 90.0
        r.update_scene(self.data, camera=cam)
        img = r.render()
        r.close()
        import matplotlib.image as mpimg
        mpimg.imsave(path, img)
        return path
