"""URDF export of the arm with the mould (link ``mould`` at frame M).

Mapping from standard DH: URDF joint j<i> turns about z of DH frame i-1, so the URDF link
``link<i>`` frame is DH frame i-1 rotated by q_i.  The constant rest of A_i,
Rz(theta_offset_i) Tz(d_i) Tx(a_i) Rx(alpha_i), is the origin of the next joint (URDF rpy =
(alpha_i, 0, theta_offset_i) since Rz(theta) Rx(alpha) = Rz(yaw) Ry(0) Rx(roll)).  Fixed
links ``dh<i>`` mark DH frame i (``flange`` = DH frame 6), ``mould`` = M.  Inertias are
written in the URDF link frame (rpy 0).  The mould link carries the mould and the scenario's
robot.payload_extra_* point mass (merged: a negative correction keeps one positive body), and the
links the scenario's link_*_delta corrections (the model holds them).  Loadable by Pinocchio,
MuJoCo and ROS tools.
"""
from __future__ import annotations

import math

import numpy as np

__all__ = ["urdf_text", "write_urdf"]


def _f(x: float) -> str:
    return repr(float(x))


def _vec(v) -> str:
    return " ".join(_f(x) for x in v)


def _inertial(mass, com, inertia) -> str:
    if mass <= 0:
        return ""
    I = np.asarray(inertia)
    return (f'    <inertial>\n      <origin xyz="{_vec(com)}" rpy="0 0 0"/>\n      <mass value="{_f(mass)}"/>\n'
            f'      <inertia ixx="{_f(I[0, 0])}" ixy="{_f(I[0, 1])}" ixz="{_f(I[0, 2])}" iyy="{_f(I[1, 1])}" '
            f'iyz="{_f(I[1, 2])}" izz="{_f(I[2, 2])}"/>\n    </inertial>\n')


def _const(dh_row):
    """Rotation (3,3) and translation (3,) of Rz(off) Tz(d) Tx(a) Rx(alpha)."""
    d, a, al, off = dh_row
    co, so = math.cos(off), math.sin(off)
    ca, sa = math.cos(al), math.sin(al)
    Rz = np.array([[co, -so, 0], [so, co, 0], [0, 0, 1.0]])
    Rx = np.array([[1.0, 0, 0], [0, ca, -sa], [0, sa, ca]])
    return Rz @ Rx, np.array([a * co, a * so, d])


def urdf_text(model, name: str = "fanuc_r2000ia_165f_mould", mould_separate: bool = True) -> str:
    """URDF of ``model`` (the mould payload as its own link fixed to the flange)."""
    out = [f'<?xml version="1.0"?>\n<robot name="{name}">\n',
           '  <!-- robomould export: standard DH of robot/data/fanuc_r2000ia_165f.toml; frames per '
           'docs/conventions.md; link "mould" = frame M. -->\n']
    out.append(f'  <link name="base_link">\n{_inertial(model.base_mass, [0, 0, 0.3], np.eye(3) * 30.0)}  </link>\n')
    parent = "base_link"
    origin_rpy = (0.0, 0.0, 0.0)
    origin_xyz = (0.0, 0.0, 0.0)
    for i in range(6):
        Rc, tc = _const(model.dh[i])
        m = model.link_mass[i]
        com = tc + Rc @ model.link_com[i]
        I = Rc @ model.link_inertia[i] @ Rc.T
        lname = f"link{i + 1}"
        out.append(f'  <link name="{lname}">\n{_inertial(m, com, I)}  </link>\n')
        lo, hi = model.q_lo[i], model.q_hi[i]
        jtype = "continuous" if not (math.isfinite(lo) and math.isfinite(hi)) else "revolute"
        limit = (f'    <limit lower="{_f(lo)}" upper="{_f(hi)}" effort="{_f(model.tau_max[i])}" '
                 f'velocity="{_f(model.qd_max[i])}"/>\n') if jtype == "revolute" else \
                (f'    <limit effort="{_f(model.tau_max[i])}" velocity="{_f(model.qd_max[i])}"/>\n')
        out.append(f'  <joint name="joint{i + 1}" type="{jtype}">\n    <parent link="{parent}"/>\n'
                   f'    <child link="{lname}"/>\n    <origin xyz="{_vec(origin_xyz)}" rpy="{_vec(origin_rpy)}"/>\n'
                   f'    <axis xyz="0 0 1"/>\n{limit}  </joint>\n')
        # fixed marker of DH frame i
        d, a, al, off = model.dh[i]
        origin_xyz = tuple(tc)
        origin_rpy = (al, 0.0, off)
        fname = "flange" if i == 5 else f"dh{i + 1}"
        out.append(f'  <link name="{fname}"/>\n  <joint name="{fname}_fixed" type="fixed">\n'
                   f'    <parent link="{lname}"/>\n    <child link="{fname}"/>\n'
                   f'    <origin xyz="{_vec(origin_xyz)}" rpy="{_vec(origin_rpy)}"/>\n  </joint>\n')
        parent = lname
    pl = model.payload
    off = model.flange_offset_m
    # the mould link is what body 6 of the dynamics holds beyond the bare flange link: the mould, the
    # robot.payload_extra_* point mass and the body-6 link correction (one positive body even when the
    # corrections are negative); frame M = the flange frame (DH 6) moved by flange_offset_m along z
    from robomould.robot.chain import inertial_from_vector, inertial_vector, transform_inertial
    from robomould.robot.errors import RobotInputError
    rest = inertial_vector(model.mass[5], model.com[5], model.inertia[5]) - \
        inertial_vector(model.link_mass[5], model.link_com[5], model.link_inertia[5])
    m, c, I = 0.0, np.zeros(3), np.zeros((3, 3))
    if abs(rest[0]) > 1e-12 or np.abs(rest).max() > 1e-9:
        if rest[0] <= 0:
            raise RobotInputError(f"robot.payload_extra_mass_kg / link corrections: the mould link would weigh "
                                  f"{rest[0]:g} kg; the URDF needs a positive mass")
        m, c, I = inertial_from_vector(transform_inertial(rest, np.eye(3), np.array([0.0, 0.0, -off])))
    inert = _inertial(m, c, I)
    out.append(f'  <link name="mould">\n{inert}  </link>\n  <joint name="mould_fixed" type="fixed">\n'
               f'    <parent link="flange"/>\n    <child link="mould"/>\n'
               f'    <origin xyz="0 0 {_f(off)}" rpy="0 0 0"/>\n  </joint>\n')
    out.append("</robot>\n")
    return "".join(out)


def write_urdf(model, path) -> None:
    from pathlib import Path
    Path(path).write_text(urdf_text(model))


def with_link_corrections(model, mass_delta=(), first_moment_delta=(), inertia_delta=()):
    """The model with corrections of its six bodies' inertial parameters (the detective's
    link_inertials: robot.link_mass_delta_kg (6), link_first_moment_delta_kg_m (18: x y z per body),
    link_inertia_delta_kgm2 (36: xx xy xz yy yz zz per body, about the link frame's origin)), given in
    the frames of this module's URDF links (link<i> = DH frame i-1 rotated by q_i) and added to the
    bare links and to the bodies of the dynamics alike (the parameters are linear in them; body 6's
    to the load it carries: urdf_text's mould link).  Empty
    = no correction.  Raises RobotInputError naming the key when a body stops being a rigid body."""
    from dataclasses import replace

    from robomould.robot.chain import inertial_from_vector, inertial_vector, physically_consistent, transform_inertial
    from robomould.robot.errors import RobotInputError
    keys = (("link_mass_delta_kg", mass_delta, 1), ("link_first_moment_delta_kg_m", first_moment_delta, 3),
            ("link_inertia_delta_kgm2", inertia_delta, 6))
    if not any(len(v) for _, v, _ in keys):
        return model
    D = np.zeros((6, 10))
    col = 0
    for name, v, w in keys:
        v = np.asarray(v, float)
        if v.size:
            if v.shape != (6 * w,):
                raise RobotInputError(f"robot.{name}: {v.size} values; expected {6 * w} ({w} per body, 6 bodies)")
            D[:, col:col + w] = v.reshape(6, w)
        col += w
    out = {k: np.array(getattr(model, k)) for k in ("link_mass", "link_com", "link_inertia", "mass", "com", "inertia")}
    for i in range(6):
        Rc, tc = _const(model.dh[i])
        dpi = transform_inertial(D[i], Rc.T, -Rc.T @ tc)    # link<i> frame -> DH frame i
        # body 6's correction goes to what it carries (urdf_text's mould link), the bare flange stays
        for pre in (("link_", "") if i < 5 else ("",)):
            pi = inertial_vector(out[pre + "mass"][i], out[pre + "com"][i], out[pre + "inertia"][i]) + dpi
            why = "mass not positive" if pi[0] <= 0 else (physically_consistent(pi) if pre == "" else None)
            if why is not None:
                raise RobotInputError(f"robot.link_mass_delta_kg, link_first_moment_delta_kg_m, link_inertia_delta_kgm2: "
                                      f"body {i + 1} ({'bare link' if pre else 'with its load'}) is no rigid body with "
                                      f"these corrections: {why}")
            out[pre + "mass"][i], out[pre + "com"][i], out[pre + "inertia"][i] = inertial_from_vector(pi)
    for a in out.values():
        a.setflags(write=False)
    return replace(model, **out)
