"""RobotArm: the servo-driven FANUC arm carrying the mould as an FMI 2.0 co-simulation slave.

Thin adapter over robot.simulate.RobotSim (built from the scenario by
master.robot_setup.make_robot; parameters in fmus/params.py, SI).  Each communication step
[t, t+h] integrates the arm with the input wrench held, with internal steps of at most
``robot.internal_step``.

Input: ``wrench.force.{x,y,z}`` [N], ``wrench.torque.{x,y,z}`` [N.m] — the wrench the powder
exerts on the mould, torque about M's origin, world axes (docs/conventions.md).

Outputs at the communication point: ``mould.position.*``, ``mould.quaternion.{w,x,y,z}``,
``mould.velocity.*``, ``mould.angular_velocity.*``, ``mould.acceleration.*``,
``mould.angular_acceleration.*`` (world axes), ``joint.q1..q6`` [rad], ``joint.qd1..6``
[rad/s], ``joint.qdd1..6`` [rad/s2], ``joint.tau1..6`` [N.m] (drive torque applied from
now on), ``interface_work`` = int (F.v + T.omega) dt into the robot (its input wrench, its
own twist, integrated with the dynamics), ``motion.reference.q1..6``.  The accelerations
use the wrench held over the last step (no direct feedthrough: outputs do not change when
the input is set, so masters need no algebraic loop).
"""
from __future__ import annotations

import logging

import numpy as np

from robomould.fmus.base import RobomouldSlave
from robomould.fmus.params import declare_params, scenario_from_values, translate_error

__all__ = ["RobotArm", "JOINTS"]

JOINTS = tuple(f"{i}" for i in range(1, 7))
XYZ = ("x", "y", "z")
WXYZ = ("w", "x", "y", "z")


log = logging.getLogger("robomould.robot")


class _CompileClock:
    """Adds the wall time numba spends compiling inside the block to the FMU's timing.compile_s
    (numba's own compile events, outermost ones only: a kernel compiles the kernels it calls).

    The first compile of the block is announced as it starts (logger ``robomould.robot``, INFO,
    which the CLI prints): a cold cache is never silent for the tens of seconds it takes."""

    def __init__(self, fmu):
        self.fmu, self.seconds = fmu, 0.0

    def __enter__(self):
        from numba.core import event

        class _Announce(event.Listener):
            said = False

            def on_start(self, ev):
                if not self.said:
                    self.said = True
                    log.info("compiling the robot's kernels (first use of this install or of changed sources; "
                             "cached afterwards)...")

            def on_end(self, ev):
                pass

        self._announce = _Announce()
        event.register("numba:compile", self._announce)
        self._rec = event.install_recorder("numba:compile")
        self._buf = self._rec.__enter__()
        return self

    def __exit__(self, *exc):
        from numba.core import event
        self._rec.__exit__(*exc)
        event.unregister("numba:compile", self._announce)
        depth, t0 = 0, 0.0
        for t, ev in self._buf.buffer:
            if ev.is_start:
                t0 = t if depth == 0 else t0
                depth += 1
            else:
                depth -= 1
                if depth == 0:
                    self.seconds += t - t0
        self.fmu["timing.compile_s"] = float(self.fmu["timing.compile_s"]) + self.seconds
        if self._announce.said:
            log.info("compiled the robot's kernels in %.1f s", self.seconds)
        return False


class RobotArm(RobomouldSlave):
    """FANUC R-2000iA/165F with the mould (robomould): powder wrench in; mould pose, twist,
    acceleration, joint angles/velocities/torques and interface work out."""

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        declare_params(self, "RobotArm")
        self.vector("wrench.force", causality="input", unit="N", lo=-1e7, hi=1e7,
                    description="force of the powder on the mould, world axes")
        self.vector("wrench.torque", causality="input", unit="N.m", lo=-1e7, hi=1e7,
                    description="torque of the powder on the mould about M's origin, world axes")
        self.vector("mould.position", causality="output", unit="m", description="position of M's origin, world")
        self.vector("mould.quaternion", WXYZ, causality="output", unit="1", start=(1.0, 0.0, 0.0, 0.0),
                    description="orientation of M (w,x,y,z), scalar first, v_W = R(q) v_M")
        self.vector("mould.velocity", causality="output", unit="m/s", description="velocity of M's origin, world")
        self.vector("mould.angular_velocity", causality="output", unit="rad/s",
                    description="angular velocity of M, world axes")
        self.vector("mould.acceleration", causality="output", unit="m/s2",
                    description="acceleration of M's origin, world (with the wrench of the last step)")
        self.vector("mould.angular_acceleration", causality="output", unit="rad/s2",
                    description="angular acceleration of M, world (with the wrench of the last step)")
        self.vector("joint", tuple(f"q{j}" for j in JOINTS), causality="output", unit="rad",
                    description="joint angle (our DH-based joint coordinates)")
        self.vector("joint", tuple(f"qd{j}" for j in JOINTS), causality="output", unit="rad/s",
                    description="joint velocity")
        self.vector("joint", tuple(f"qdd{j}" for j in JOINTS), causality="output", unit="rad/s2",
                    description="joint acceleration (with the wrench of the last step)")
        self.vector("joint", tuple(f"tau{j}" for j in JOINTS), causality="output", unit="N.m",
                    description="drive torque (motor side with joint_elasticity), positive in the sense of q")
        self.vector("motion.reference", tuple(f"q{j}" for j in JOINTS), causality="output", unit="rad",
                    description="reference joint angle of the motion generator")
        self.real("interface_work", causality="output", unit="J",
                  description="work flowing into the robot through the mould, int (F.v + T.w) dt")
        self.real("timing.compile_s", causality="local", unit="s",
                  description="wall time spent compiling the robot's kernels (numba; 0 when cached)")
        self.sim = None
        # Initial unknowns are computed in initialisation mode: an importer may read the outputs
        # before exitInitializationMode (libcosim does, to propagate initial values), and then
        # sees the initial state the parameters set so far give, not the declared start values.
        self._preview_key = None
        for var in self.vars.values():
            m = self.meta.get(var.name)
            if m is not None and m.causality == "output":
                var.getter = (lambda n=var.name: self._output(n))

    def _output(self, name):
        if not self._initialized and self._failure is None:
            key = tuple(repr(self[p]) for p, m in self.meta.items() if m.causality == "parameter")
            if key != self._preview_key:
                self._preview_key = key
                try:
                    self._build(quiet=True)
                    with _CompileClock(self):
                        self.sim.reset(float(self._t))
                        self._publish()
                except Exception:  # reported by exitInitializationMode, which builds again
                    self.sim = None
        return self._val[name]

    def model_setup(self, t0):
        self._build(quiet=False)
        with _CompileClock(self) as clock:
            self.sim.reset(float(t0))
            self._publish()
        if clock.seconds > 1.0:   # a cold cache: said, and booked as compile time in timing.json
            self.log(f"{self.instance_name}: compiled the robot's kernels in {clock.seconds:.1f} s "
                     "(cached for the next run)")

    def _build(self, quiet: bool):
        values = {p: self[p] for p in self.meta}
        try:
            self.scenario = scenario_from_values(values, "RobotArm")
        except Exception as e:
            raise ValueError(translate_error(str(e), "RobotArm")) from None
        import warnings

        from robomould.scenario.build import make_robot
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            try:
                self.sim = make_robot(self.scenario)
            except Exception as e:
                raise ValueError(translate_error(str(e), "RobotArm")) from None
        for w in caught if not quiet else ():
            self.log(f"{self.instance_name}: warning: {translate_error(str(w.message), 'RobotArm')}",
                     status=_status("warning"))

    def model_step(self, t, h):
        w = np.concatenate([self.vec("wrench.force"), self.vec("wrench.torque")])
        self.sim.do_step(float(t), float(h), w)
        self._publish()

    def _publish(self):
        o = self.sim.outputs()
        self.set_vec("mould.position", o["mould_position"])
        self.set_vec("mould.quaternion", o["mould_quaternion"], WXYZ)
        tw, acc = o["mould_twist"], o["mould_acceleration"]
        self.set_vec("mould.velocity", tw[:3])
        self.set_vec("mould.angular_velocity", tw[3:])
        self.set_vec("mould.acceleration", acc[:3])
        self.set_vec("mould.angular_acceleration", acc[3:])
        for key, pre in (("q", "q"), ("qd", "qd"), ("qdd", "qdd"), ("tau", "tau")):
            self.set_vec("joint", o[key], tuple(f"{pre}{j}" for j in JOINTS))
        q_ref, _, _ = self.sim.motion.reference(self.sim.t)
        self.set_vec("motion.reference", q_ref, tuple(f"q{j}" for j in JOINTS))
        self["interface_work"] = float(o["interface_work"])

    def model_state(self):
        return None if self.sim is None else self.sim.get_state()

    def set_model_state(self, s):
        if s is not None:
            self.sim.set_state(s)


def _status(name):
    from pythonfmu.enums import Fmi2Status
    return getattr(Fmi2Status, name)
