#!/usr/bin/env python3
"""Plausible inertial model of the KUKA LWR4+ (+ a straight laparoscopic tool) for trocar.

This script is the single source of truth for control/robots/lwr4plus.urdf.

No physically consistent, identified per-link inertia set of the LWR4+ is public (see
docs/lwr4plus-model.md and shared/reference/lwr4-model.md). We therefore build every link from an
explicit solid model -- solid / hollow cylinders and boxes with assumed masses, placed in the link
frame -- and combine them with the parallel-axis theorem. Because each part is a real solid, the
combined tensor of every link is positive definite and satisfies the triangle inequalities by
construction; the script asserts this anyway (on the exact values *and* on the rounded values that
are written into the URDF), and asserts that every centre of mass lies inside the link's bounding
cylinder.

Usage (standard library only; numpy is used for a cross-check when it is importable):
    python3 scripts/lwr4plus_inertia.py              # report + checks
    python3 scripts/lwr4plus_inertia.py --markdown   # table for docs/lwr4plus-model.md
    python3 scripts/lwr4plus_inertia.py --urdf > control/robots/lwr4plus.urdf

Conventions: link frames as in the URDF (all joint origins are pure z offsets with rpy 0, so at
q = 0 every link frame is parallel to the base frame). Units SI: kg, m, kg*m^2.
"""

import argparse
import math
import sys

# --------------------------------------------------------------------------------------------
# Solid primitives. Each returns a part: dict(name, m, c, I) with I the 3x3 inertia tensor about
# the part's own centre of mass, expressed in the link frame. Axes are link-frame axes 'x'/'y'/'z'.
# --------------------------------------------------------------------------------------------

AXES = {"x": 0, "y": 1, "z": 2}
RHO_STEEL = 7900.0  # kg/m^3, AISI 304 stainless (instrument shaft)


def _diag_axis(axial, transverse, axis):
    d = [transverse, transverse, transverse]
    d[AXES[axis]] = axial
    return [[d[0], 0.0, 0.0], [0.0, d[1], 0.0], [0.0, 0.0, d[2]]]


def hollow_cylinder(name, m, r_out, r_in, length, axis, centre):
    """Thick-walled tube (r_in = 0: solid cylinder) of length `length` along `axis`."""
    assert m > 0 and r_out > r_in >= 0 and length > 0
    axial = 0.5 * m * (r_out ** 2 + r_in ** 2)
    transverse = m * (3.0 * (r_out ** 2 + r_in ** 2) + length ** 2) / 12.0
    return dict(name=name, m=m, c=list(centre), I=_diag_axis(axial, transverse, axis),
                shape="tube" if r_in > 0 else "cylinder",
                dims=dict(r_out=r_out, r_in=r_in, length=length, axis=axis))


def solid_cylinder(name, m, r, length, axis, centre):
    return hollow_cylinder(name, m, r, 0.0, length, axis, centre)


def box(name, m, sx, sy, sz, centre):
    assert m > 0 and sx > 0 and sy > 0 and sz > 0
    ixx = m * (sy ** 2 + sz ** 2) / 12.0
    iyy = m * (sx ** 2 + sz ** 2) / 12.0
    izz = m * (sx ** 2 + sy ** 2) / 12.0
    return dict(name=name, m=m, c=list(centre), I=[[ixx, 0, 0], [0, iyy, 0], [0, 0, izz]],
                shape="box", dims=dict(sx=sx, sy=sy, sz=sz))


def tube_mass(rho, r_out, r_in, length):
    return rho * math.pi * (r_out ** 2 - r_in ** 2) * length


def combine(parts):
    """Total mass, COM and inertia about the COM (parallel-axis theorem, link frame)."""
    m = sum(p["m"] for p in parts)
    c = [sum(p["m"] * p["c"][k] for p in parts) / m for k in range(3)]
    I = [[0.0] * 3 for _ in range(3)]
    for p in parts:
        d = [p["c"][k] - c[k] for k in range(3)]
        d2 = sum(x * x for x in d)
        for i in range(3):
            for j in range(3):
                I[i][j] += p["I"][i][j] + p["m"] * ((d2 if i == j else 0.0) - d[i] * d[j])
    return m, c, I


# --------------------------------------------------------------------------------------------
# 3x3 symmetric eigen-decomposition (cyclic Jacobi), pure Python.
# --------------------------------------------------------------------------------------------

def eig_sym3(A):
    a = [row[:] for row in A]
    v = [[1.0 if i == j else 0.0 for j in range(3)] for i in range(3)]
    for _ in range(100):
        off = sum(a[i][j] ** 2 for i in range(3) for j in range(3) if i != j)
        if off < 1e-30:
            break
        for p in range(3):
            for q in range(p + 1, 3):
                if abs(a[p][q]) < 1e-300:
                    continue
                theta = (a[q][q] - a[p][p]) / (2.0 * a[p][q])
                t = math.copysign(1.0, theta) / (abs(theta) + math.sqrt(theta * theta + 1.0))
                cs = 1.0 / math.sqrt(t * t + 1.0)
                sn = t * cs
                for k in range(3):  # A <- A J
                    akp, akq = a[k][p], a[k][q]
                    a[k][p] = cs * akp - sn * akq
                    a[k][q] = sn * akp + cs * akq
                for k in range(3):  # A <- J^T A
                    apk, aqk = a[p][k], a[q][k]
                    a[p][k] = cs * apk - sn * aqk
                    a[q][k] = sn * apk + cs * aqk
                for k in range(3):
                    vkp, vkq = v[k][p], v[k][q]
                    v[k][p] = cs * vkp - sn * vkq
                    v[k][q] = sn * vkp + cs * vkq
    vals = [a[i][i] for i in range(3)]
    order = sorted(range(3), key=lambda i: vals[i])
    return [vals[i] for i in order], [[v[k][i] for k in range(3)] for i in order]


# --------------------------------------------------------------------------------------------
# The model. Geometry facts: joint offsets of CentroEPiaggio/kuka-lwr (lwr_description), limits
# of the same file (= datasheet), friction from Jubien et al. 2014 (as coded in ISIR-SYROCO/kukaKDL).
# Everything in PARTS (masses, radii, placements) is our own assumption, documented in
# docs/lwr4plus-model.md.
# --------------------------------------------------------------------------------------------

DEG = math.pi / 180.0

# (joint, parent, child, z offset, axis, pos limit deg, vel rad/s, effort Nm, FV, FS, soft deg)
JOINTS = [
    ("lwr_a1_joint", "lwr_base", "lwr_link_1", 0.11, (0, 0, 1), 170, 1.9199, 176, 14.4, 11.9, 169),
    ("lwr_a2_joint", "lwr_link_1", "lwr_link_2", 0.2005, (0, -1, 0), 120, 1.9199, 176, 15.3, 11.5, 119),
    ("lwr_e1_joint", "lwr_link_2", "lwr_link_3", 0.20, (0, 0, 1), 170, 2.2340, 100, 6.55, 8.98, 169),
    ("lwr_a3_joint", "lwr_link_3", "lwr_link_4", 0.20, (0, 1, 0), 120, 2.2340, 100, 11.0, 8.35, 119),
    ("lwr_a4_joint", "lwr_link_4", "lwr_link_5", 0.20, (0, 0, 1), 170, 3.5605, 100, 4.29, 8.31, 169),
    ("lwr_a5_joint", "lwr_link_5", "lwr_link_6", 0.19, (0, -1, 0), 120, 3.2114, 38, 2.26, 4.72, 119),
    ("lwr_a6_joint", "lwr_link_6", "lwr_link_7", 0.078, (0, 0, 1), 170, 3.2114, 38, 1.6, 6.04, 169),
]

TOOL_TIP_Z = 0.22  # straight 0.22 m tool along the flange z axis (paper 000, Sec. 3)

# Per link: parts, COM bounds (radius about the link z axis, z range), visual/collision cylinders
# (radius, length, xyz, axis) and a one-line description.
LINKS = {}

LINKS["lwr_base"] = dict(
    doc="fixed base (robot foot), z in [0, 0.11]; carries the A1 drive",
    parts=[
        solid_cylinder("mounting plate (aluminium)", 0.45, 0.070, 0.012, "z", (0, 0, 0.006)),
        hollow_cylinder("base housing shell", 0.65, 0.070, 0.063, 0.098, "z", (0, 0, 0.061)),
        solid_cylinder("A1 drive unit (motor, brake, harmonic drive, torque sensor)", 1.10,
                       0.050, 0.080, "z", (0, 0, 0.068)),
        box("connector panel + power electronics (rear)", 0.20, 0.025, 0.060, 0.050, (-0.045, 0, 0.040)),
    ],
    bounds=(0.070, 0.0, 0.11),
    geom=[(0.070, 0.11, (0, 0, 0.055), "z")],
)

LINKS["lwr_link_1"] = dict(
    doc="A1 output to shoulder, z in [0, 0.2005]; carries the A2 drive (axis y) at its top",
    parts=[
        hollow_cylinder("A1 output bearing + torque-sensor ring", 0.30, 0.065, 0.030, 0.025, "z",
                        (0, 0, 0.0125)),
        hollow_cylinder("housing shell (cast aluminium)", 0.85, 0.065, 0.059, 0.2005, "z",
                        (0, 0, 0.10025)),
        solid_cylinder("A2 drive unit on its axis, motor side +y", 1.20, 0.048, 0.075, "y",
                       (0, 0.030, 0.2005)),
        box("joint electronics + cabling", 0.25, 0.050, 0.025, 0.100, (0, 0.035, 0.080)),
    ],
    bounds=(0.065, 0.0, 0.2005),
    geom=[(0.065, 0.2005 - 0.065, (0, 0, (0.2005 - 0.065) / 2), "z"),
          (0.065, 0.13, (0, 0, 0.2005 - 0.0), "y")],
)

LINKS["lwr_link_2"] = dict(
    doc="shoulder to E1, z in [0, 0.20]; A2 output hub (axis y, side -y) at the bottom, E1 drive on top",
    parts=[
        solid_cylinder("A2 output hub + output bearing, side -y", 0.45, 0.050, 0.040, "y",
                       (0, -0.040, 0)),
        hollow_cylinder("housing shell (cast aluminium)", 0.75, 0.065, 0.059, 0.170, "z",
                        (0, 0, 0.115)),
        solid_cylinder("E1 drive unit (coaxial)", 1.10, 0.045, 0.080, "z", (0, 0, 0.150)),
        box("joint electronics + cabling", 0.25, 0.050, 0.025, 0.080, (0, -0.035, 0.070)),
    ],
    bounds=(0.065, 0.0, 0.20),
    geom=[(0.065, 0.20 - 0.065, (0, 0, 0.065 + (0.20 - 0.065) / 2), "z"),
          (0.065, 0.13, (0, 0, 0), "y")],
)

LINKS["lwr_link_3"] = dict(
    doc="E1 output to elbow, z in [0, 0.20]; carries the A3 drive (axis y, motor side -y) at its top",
    parts=[
        hollow_cylinder("E1 output bearing + torque-sensor ring", 0.28, 0.065, 0.030, 0.025, "z",
                        (0, 0, 0.0125)),
        hollow_cylinder("housing shell (cast aluminium)", 0.80, 0.065, 0.059, 0.200, "z",
                        (0, 0, 0.100)),
        solid_cylinder("A3 drive unit on its axis, motor side -y", 1.12, 0.046, 0.072, "y",
                       (0, -0.030, 0.200)),
        box("joint electronics + cabling", 0.25, 0.050, 0.025, 0.100, (0, -0.035, 0.080)),
    ],
    bounds=(0.065, 0.0, 0.20),
    geom=[(0.065, 0.20 - 0.065, (0, 0, (0.20 - 0.065) / 2), "z"),
          (0.065, 0.13, (0, 0, 0.20), "y")],
)

LINKS["lwr_link_4"] = dict(
    doc="elbow to A4, z in [0, 0.20]; A3 output hub (axis y, side +y) at the bottom, A4 drive on top",
    parts=[
        solid_cylinder("A3 output hub + output bearing, side +y", 0.42, 0.050, 0.040, "y",
                       (0, 0.040, 0)),
        hollow_cylinder("housing shell (cast aluminium)", 0.72, 0.065, 0.059, 0.170, "z",
                        (0, 0, 0.115)),
        solid_cylinder("A4 drive unit (coaxial)", 1.06, 0.045, 0.080, "z", (0, 0, 0.150)),
        box("joint electronics + cabling", 0.25, 0.050, 0.025, 0.080, (0, 0.035, 0.070)),
    ],
    bounds=(0.065, 0.0, 0.20),
    geom=[(0.065, 0.20 - 0.065, (0, 0, 0.065 + (0.20 - 0.065) / 2), "z"),
          (0.065, 0.13, (0, 0, 0), "y")],
)

LINKS["lwr_link_5"] = dict(
    doc="A4 output to wrist centre, z in [0, 0.19]; carries the A5 drive (axis y, motor side +y)",
    parts=[
        hollow_cylinder("A4 output bearing + torque-sensor ring", 0.20, 0.060, 0.028, 0.020, "z",
                        (0, 0, 0.010)),
        hollow_cylinder("housing shell (cast aluminium)", 0.52, 0.060, 0.055, 0.190, "z",
                        (0, 0, 0.095)),
        solid_cylinder("A5 drive unit on its axis, motor side +y", 0.78, 0.038, 0.065, "y",
                       (0, 0.025, 0.190)),
        box("joint electronics + cabling", 0.20, 0.040, 0.025, 0.080, (0, 0.030, 0.080)),
    ],
    bounds=(0.060, 0.0, 0.19),
    geom=[(0.060, 0.19 - 0.060, (0, 0, (0.19 - 0.060) / 2), "z"),
          (0.060, 0.12, (0, 0, 0.19), "y")],
)

LINKS["lwr_link_6"] = dict(
    doc="wrist centre to flange, z in [0, 0.078]; wrist housing around A5 (axis y) + A6 drive",
    parts=[
        hollow_cylinder("wrist housing shell around the A5 axis", 0.30, 0.055, 0.050, 0.100, "y",
                        (0, 0, 0)),
        solid_cylinder("A5 output hub, side -y", 0.24, 0.040, 0.030, "y", (0, -0.035, 0)),
        solid_cylinder("A6 drive unit (coaxial)", 0.52, 0.035, 0.060, "z", (0, 0, 0.040)),
        hollow_cylinder("A6 output bearing housing", 0.12, 0.045, 0.035, 0.020, "z", (0, 0, 0.065)),
    ],
    bounds=(0.055, 0.0, 0.078),
    geom=[(0.055, 0.11, (0, 0, 0), "y"),
          (0.045, 0.078, (0, 0, 0.039), "z")],
)

LINKS["lwr_link_7"] = dict(
    doc="rotating output flange (A6 output), frame = flange face; body behind it, z in [-0.04, 0]",
    parts=[
        solid_cylinder("flange disc (ISO 9409-1-A50 style, d 63 mm)", 0.17, 0.0315, 0.018, "z",
                       (0, 0, -0.009)),
        solid_cylinder("output shaft", 0.06, 0.015, 0.022, "z", (0, 0, -0.029)),
    ],
    bounds=(0.0315, -0.04, 0.0),
    geom=[(0.0315, 0.018, (0, 0, -0.009), "z")],
)

SHAFT_RO, SHAFT_RI, SHAFT_Z0 = 0.0050, 0.0042, 0.067  # 10 mm laparoscopic shaft
SHAFT_L = TOOL_TIP_Z - SHAFT_Z0
LINKS["tool"] = dict(
    doc="straight laparoscopic instrument: adapter + drive housing + 10 mm shaft to z = 0.22",
    parts=[
        solid_cylinder("tool adapter plate (aluminium)", 0.09, 0.0315, 0.012, "z", (0, 0, 0.006)),
        solid_cylinder("instrument drive housing (polymer + steel)", 0.22, 0.028, 0.055, "z",
                       (0, 0, 0.012 + 0.0275)),
        hollow_cylinder("shaft tube, stainless, OD 10 mm, wall 0.8 mm",
                        tube_mass(RHO_STEEL, SHAFT_RO, SHAFT_RI, SHAFT_L),
                        SHAFT_RO, SHAFT_RI, SHAFT_L, "z", (0, 0, SHAFT_Z0 + SHAFT_L / 2)),
        solid_cylinder("inner actuation rod, stainless, d 3 mm",
                       tube_mass(RHO_STEEL, 0.0015, 0.0, SHAFT_L), 0.0015, SHAFT_L, "z",
                       (0, 0, SHAFT_Z0 + SHAFT_L / 2)),
    ],
    bounds=(0.0315, 0.0, TOOL_TIP_Z),
    geom=[(0.0315, 0.012, (0, 0, 0.006), "z"),
          (0.028, 0.055, (0, 0, 0.0395), "z"),
          (SHAFT_RO, SHAFT_L, (0, 0, SHAFT_Z0 + SHAFT_L / 2), "z")],
)

LINK_ORDER = ["lwr_base"] + ["lwr_link_%d" % i for i in range(1, 8)] + ["tool"]


# --------------------------------------------------------------------------------------------
# Formatting and checks
# --------------------------------------------------------------------------------------------

def fmt(x, sig=7):
    if abs(x) < 1e-15:
        return "0"
    s = "%.*g" % (sig, x)
    return s


def fmt_len(x):
    s = "%.6f" % x
    s = s.rstrip("0").rstrip(".") if "." in s else s
    return "0" if s in ("-0", "") else s


def rounded(m, c, I):
    """The values exactly as written into the URDF."""
    mr = float(fmt(m, 6))
    cr = [float(fmt_len(x)) for x in c]
    Ir = [[float(fmt(I[i][j])) for j in range(3)] for i in range(3)]
    return mr, cr, Ir


def check(name, m, c, I, bounds, tol=0.0):
    errs = []
    if not m > 0:
        errs.append("mass not positive")
    if any(abs(I[i][j] - I[j][i]) > 1e-15 for i in range(3) for j in range(3)):
        errs.append("tensor not symmetric")
    vals, _ = eig_sym3(I)
    if not vals[0] > 0:
        errs.append("not positive definite (eigenvalues %s)" % vals)
    # triangle inequality on the principal moments and on the link-frame diagonal
    for label, (a, b, cc) in (("principal", vals), ("diagonal", (I[0][0], I[1][1], I[2][2]))):
        for x, y, z in ((a, b, cc), (b, cc, a), (cc, a, b)):
            if x + y < z * (1 - 1e-12) - tol:
                errs.append("%s triangle inequality violated: %g + %g < %g" % (label, x, y, z))
    # COM inside the link's bounding cylinder
    r_max, z_lo, z_hi = bounds
    r = math.hypot(c[0], c[1])
    if r > r_max or not (z_lo <= c[2] <= z_hi):
        errs.append("COM %s outside bounding cylinder r<=%g, z in [%g, %g]" % (c, r_max, z_lo, z_hi))
    if errs:
        raise AssertionError("%s: %s" % (name, "; ".join(errs)))
    return vals


def principal_tilt_deg(vecs):
    """Largest angle (deg) between a principal axis and the link-frame axis nearest to it."""
    return max(math.degrees(math.acos(min(1.0, max(abs(x) for x in v)))) for v in vecs)


def compute():
    out = {}
    for name in LINK_ORDER:
        spec = LINKS[name]
        m, c, I = combine(spec["parts"])
        vals = check(name, m, c, I, spec["bounds"])
        mr, cr, Ir = rounded(m, c, I)
        check(name + " (rounded)", mr, cr, Ir, spec["bounds"])
        _, vecs = eig_sym3(I)
        out[name] = dict(m=m, c=c, I=I, principal=vals, vecs=vecs)
    try:  # optional cross-check
        import numpy as np
        for name, d in out.items():
            ev = np.linalg.eigvalsh(np.array(d["I"]))
            assert np.allclose(sorted(ev), d["principal"], rtol=1e-9, atol=1e-15), name
    except ImportError:
        pass
    return out


# --------------------------------------------------------------------------------------------
# Output
# --------------------------------------------------------------------------------------------

def report(out):
    moving = 0.0
    for name in LINK_ORDER:
        d = out[name]
        spec = LINKS[name]
        print("%s -- %s" % (name, spec["doc"]))
        for p in spec["parts"]:
            print("    part %-62s m=%.4f c=(%s)" % (p["name"], p["m"], ", ".join(fmt_len(x) for x in p["c"])))
        print("  mass   %s kg" % fmt(d["m"], 6))
        print("  COM    (%s) m" % ", ".join(fmt_len(x) for x in d["c"]))
        I = d["I"]
        print("  I_com  ixx=%s ixy=%s ixz=%s iyy=%s iyz=%s izz=%s" % tuple(
            fmt(v) for v in (I[0][0], I[0][1], I[0][2], I[1][1], I[1][2], I[2][2])))
        print("  principal moments %s ; principal axes tilted up to %.1f deg from the link axes" % (
            ", ".join(fmt(v, 5) for v in d["principal"]), principal_tilt_deg(d["vecs"])))
        if name != "lwr_base":
            moving += d["m"]
    arm = moving - out["tool"]["m"]
    print()
    print("moving arm mass (links 1-7):   %.4f kg" % arm)
    print("tool mass:                     %.4f kg" % out["tool"]["m"])
    print("moving mass incl. tool:        %.4f kg" % moving)
    print("total incl. base and tool:     %.4f kg" % (moving + out["lwr_base"]["m"]))
    print("checks passed: positive definite, triangle inequalities (principal + diagonal), "
          "COM inside bounding cylinders, also after rounding")


def markdown(out):
    print("| link | mass (kg) | COM x, y, z (m, link frame) | ixx | iyy | izz | iyz | ixz | principal moments (kg·m²) | COM bound (r; z range) |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for name in LINK_ORDER:
        d = out[name]
        I = d["I"]
        b = LINKS[name]["bounds"]
        print("| %s | %s | %s | %s | %s | %s | %s | %s | %s | %s; [%s, %s] |" % (
            name, fmt(d["m"], 6), ", ".join(fmt_len(x) for x in d["c"]),
            fmt(I[0][0], 5), fmt(I[1][1], 5), fmt(I[2][2], 5), fmt(I[1][2], 4), fmt(I[0][2], 4),
            ", ".join(fmt(v, 4) for v in d["principal"]), fmt_len(b[0]), fmt_len(b[1]), fmt_len(b[2])))
    moving = sum(out[n]["m"] for n in LINK_ORDER[1:8])
    print()
    print("Moving arm mass %.3f kg; tool %.3f kg; base %.3f kg; total %.3f kg." % (
        moving, out["tool"]["m"], out["lwr_base"]["m"], moving + out["tool"]["m"] + out["lwr_base"]["m"]))


def xyz(v):
    return " ".join(fmt_len(x) for x in v)


def geom_xml(g, material, indent):
    r, length, pos, axis = g
    rpy = {"z": "0 0 0", "y": "1.5707963 0 0", "x": "0 1.5707963 0"}[axis]
    s = indent
    vis = (f'{s}<visual>\n{s}  <origin xyz="{xyz(pos)}" rpy="{rpy}"/>\n'
           f'{s}  <geometry><cylinder radius="{fmt_len(r)}" length="{fmt_len(length)}"/></geometry>\n'
           f'{s}  <material name="{material}"/>\n{s}</visual>\n')
    col = (f'{s}<collision>\n{s}  <origin xyz="{xyz(pos)}" rpy="{rpy}"/>\n'
           f'{s}  <geometry><cylinder radius="{fmt_len(r)}" length="{fmt_len(length)}"/></geometry>\n'
           f'{s}</collision>\n')
    return vis, col


def link_xml(name, d, material):
    I = d["I"]
    lines = [f'  <link name="{name}">\n',
             f'    <!-- {LINKS[name]["doc"].replace("--", "-")} -->\n',
             '    <inertial>\n',
             f'      <origin xyz="{xyz(d["c"])}" rpy="0 0 0"/>\n',
             f'      <mass value="{fmt(d["m"], 6)}"/>\n',
             '      <inertia ixx="%s" ixy="%s" ixz="%s" iyy="%s" iyz="%s" izz="%s"/>\n' % tuple(
                 fmt(v) for v in (I[0][0], I[0][1], I[0][2], I[1][1], I[1][2], I[2][2])),
             '    </inertial>\n']
    vis, col = [], []
    for g in LINKS[name]["geom"]:
        v, c = geom_xml(g, material, "    ")
        vis.append(v)
        col.append(c)
    lines += vis + col + ['  </link>\n']
    return "".join(lines)


def urdf(out):
    w = sys.stdout.write
    w('<?xml version="1.0"?>\n')
    w('<!--\n'
      '  KUKA LWR4+ with a straight 0.22 m laparoscopic tool: trocar robot description.\n'
      '  GENERATED by: python3 scripts/lwr4plus_inertia.py (option urdf). Do not edit by hand: change the\n'
      '  script and '
      'regenerate. Sources and reasoning: docs/lwr4plus-model.md.\n'
      '  Kinematics: joint offsets of CentroEPiaggio/kuka-lwr (lwr_description), all joint origins pure\n'
      '  z offsets, rpy 0. Limits: datasheet values (same file). Joint friction: Jubien et al. 2014\n'
      '  (damping = viscous FV in N m s/rad, friction = Coulomb FS in N m). Soft limits: KRL clamp\n'
      '  +-169 / +-119 deg (RCPRG fri_start.src). Inertial parameters: PLAUSIBLE, NOT IDENTIFIED; built\n'
      '  from explicit solid models of each link (see the script); no identified per-link set of the\n'
      '  LWR4+ is public.\n'
      '  Named points: shoulder = lwr_link_2 origin, elbow = lwr_link_4 origin,\n'
      '  wrist centre = lwr_link_6 origin, flange = lwr_link_7 origin, tool tip = tool_tip origin.\n'
      '-->\n')
    w('<robot name="lwr4plus">\n')
    w('  <material name="lwr_orange"><color rgba="1.0 0.45 0.0 1.0"/></material>\n')
    w('  <material name="lwr_grey"><color rgba="0.55 0.55 0.55 1.0"/></material>\n')
    w('  <material name="tool_steel"><color rgba="0.8 0.8 0.82 1.0"/></material>\n\n')
    w(link_xml("lwr_base", out["lwr_base"], "lwr_grey"))
    for (jn, parent, child, z, axis, pos_deg, vel, eff, fv, fs, soft_deg) in JOINTS:
        lim = pos_deg * DEG
        soft = soft_deg * DEG
        w(f'\n  <joint name="{jn}" type="revolute">\n'
          f'    <parent link="{parent}"/>\n'
          f'    <child link="{child}"/>\n'
          f'    <origin xyz="0 0 {fmt_len(z)}" rpy="0 0 0"/>\n'
          f'    <axis xyz="{axis[0]} {axis[1]} {axis[2]}"/>\n'
          f'    <limit lower="{-lim:.7f}" upper="{lim:.7f}" velocity="{vel}" effort="{eff}"/>\n'
          f'    <dynamics damping="{fv}" friction="{fs}"/>\n'
          f'    <safety_controller soft_lower_limit="{-soft:.7f}" soft_upper_limit="{soft:.7f}" '
          f'k_position="100" k_velocity="2"/>\n'
          f'  </joint>\n\n')
        w(link_xml(child, out[child], "lwr_orange" if child != "lwr_link_7" else "lwr_grey"))
    w('\n  <joint name="lwr_flange_joint" type="fixed">\n'
      '    <parent link="lwr_link_7"/>\n    <child link="lwr_flange"/>\n'
      '    <origin xyz="0 0 0" rpy="0 0 0"/>\n  </joint>\n\n'
      '  <!-- flange frame (mounting face, ISO 9409-1-A50), massless -->\n'
      '  <link name="lwr_flange"/>\n')
    w('\n  <joint name="tool_mount_joint" type="fixed">\n'
      '    <parent link="lwr_flange"/>\n    <child link="tool"/>\n'
      '    <origin xyz="0 0 0" rpy="0 0 0"/>\n  </joint>\n\n')
    w(link_xml("tool", out["tool"], "tool_steel"))
    w('\n  <joint name="tool_tip_joint" type="fixed">\n'
      '    <parent link="tool"/>\n    <child link="tool_tip"/>\n'
      f'    <origin xyz="0 0 {fmt_len(TOOL_TIP_Z)}" rpy="0 0 0"/>\n  </joint>\n\n'
      '  <!-- tool tip frame (massless), 0.22 m from the flange along its z axis -->\n'
      '  <link name="tool_tip"/>\n')
    w('</robot>\n')


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    g = ap.add_mutually_exclusive_group()
    g.add_argument("--urdf", action="store_true", help="print the URDF to stdout")
    g.add_argument("--markdown", action="store_true", help="print the markdown table")
    a = ap.parse_args()
    out = compute()
    if a.urdf:
        urdf(out)
    elif a.markdown:
        markdown(out)
    else:
        report(out)


if __name__ == "__main__":
    main()
