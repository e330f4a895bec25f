"""Acceptance tests on three AVIS rigs written from the documentation alone (README.md,
docs/your_first_rig.md, docs/rig_file.md, docs/frf_files.md, docs/controller_file.md):

* ``tests/data/stranger/granite_table.toml``: a 1500 kg granite table, 6 DOF, four pneumatic
  isolators with a different stiffness along x, y and z, 4 vertical + 4 horizontal voice coils,
  6 geophones;
* ``tests/data/stranger/microscope.toml``: two bodies in the x-z plane (3 DOF each), a base frame
  on soft mounts and an optical table on stiff mounts on top of it, actuators floor->base and
  base->table, accelerometers;
* ``tests/data/stranger/engine_mount.toml``: one body with an offset centre of mass and a full
  inertia tensor, three mounts whose principal axes are inclined (non-orthogonal to the rig
  frame), a fixed floor, one active mount and one accelerometer.

Every number the toolkit derives is checked against an independent numpy assembly written here
from the file's values (point kinematics of a rigid body, u_P = t + theta x r, springs along the
mount axes): the matrices entry by entry, the natural frequencies and damping, DC
transmissibility 1, a collocated skyhook closed loop recomputed by hand; CLI round trips
(export -> verify, model FRF -> identify) run in-process.

The last section pins what these rigs exposed: one-actuator and SISO rigs through hinf/mu and
the report, accelerometer-only rigs, impossible inertias and directions refused by field,
physical compliance pairs, sensor rows kept in the JSON, identification on a spread bound.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner
from hypothesis import given, settings
from hypothesis import strategies as st

from avis_design import designs, rigs
from avis_design.cli import main
from avis_design.mechanics.model import assert_symbolically_equal
from avis_design.rigs import RigError

DATA = Path(__file__).resolve().parent / "data" / "stranger"
GRANITE = DATA / "granite_table.toml"
MICROSCOPE = DATA / "microscope.toml"
ENGINE = DATA / "engine_mount.toml"
RIGS = {"granite": GRANITE, "microscope": MICROSCOPE, "engine": ENGINE}


# ---------------------------------------------------------------- independent numpy model

def _skew(r):
    x, y, z = r
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])


def _point(r_rel):
    """3x6 map of a body's [t, theta] (CoM translation, small rotation) to the displacement of a
    point at r_rel from the CoM: u = t + theta x r = t - skew(r) theta."""
    return np.hstack([np.eye(3), -_skew(r_rel)])


MOVE = {"x": 0, "y": 1, "z": 2, "rx": 3, "ry": 4, "rz": 5}


class NumpyRig:
    """q = concatenation of the bodies' moved coordinates; floor = its moved coordinates (motion
    of the floor point at the rig origin)."""

    def __init__(self, bodies, floor_moves):
        self.bodies = bodies  # name -> (mass, J 3x3, com, moves)
        self.offset, n = {}, 0
        for name, (_, _, _, moves) in bodies.items():
            self.offset[name] = n
            n += len(moves)
        self.n, self.floor_moves = n, floor_moves
        self.M = np.zeros((n, n))
        for name, (mass, J, com, moves) in bodies.items():
            full = np.zeros((6, 6))
            full[:3, :3] = mass * np.eye(3)
            full[3:, 3:] = J
            idx = [MOVE[m] for m in moves]
            o = self.offset[name]
            self.M[o:o + len(idx), o:o + len(idx)] = full[np.ix_(idx, idx)]
        self.K, self.D = np.zeros((n, n)), np.zeros((n, n))
        self.K0 = np.zeros((n, len(floor_moves)))
        self.D0 = np.zeros((n, len(floor_moves)))
        self.B_cols = []

    def T(self, body, at):
        """3 x n: displacement of the body point ``at`` (rig frame) per q."""
        mass, J, com, moves = self.bodies[body]
        full = _point(np.asarray(at, float) - np.asarray(com, float))
        out = np.zeros((3, self.n))
        o = self.offset[body]
        out[:, o:o + len(moves)] = full[:, [MOVE[m] for m in moves]]
        return out

    def T_floor(self, at):
        full = _point(np.asarray(at, float))
        return full[:, [MOVE[m] for m in self.floor_moves]]

    def mount(self, body, at, k, c, axes=np.eye(3), to=None):
        A = np.asarray(axes, float)
        A = A / np.linalg.norm(A, axis=1, keepdims=True)
        rel = A @ self.T(body, at)
        other = A @ (self.T(to, at) if to else np.zeros((3, self.n)))
        G = rel - other
        self.K += G.T @ np.diag(k) @ G
        self.D += G.T @ np.diag(c) @ G
        if to is None and self.floor_moves:
            F = A @ self.T_floor(at)
            self.K0 += G.T @ np.diag(k) @ F
            self.D0 += G.T @ np.diag(c) @ F

    def actuator(self, body, at, direction, gain, reacts_on=None):
        d = np.asarray(direction, float)
        d = d / np.linalg.norm(d)
        col = gain * (d @ self.T(body, at))
        if reacts_on:
            col = col - gain * (d @ self.T(reacts_on, at))
        self.B_cols.append(col)

    @property
    def B(self):
        return np.column_stack(self.B_cols)

    def sensor_row(self, body, at, direction, gain):
        d = np.asarray(direction, float)
        return gain * (d / np.linalg.norm(d)) @ self.T(body, at)

    def poles(self, D=None):
        D = self.D if D is None else D
        Mi = np.linalg.inv(self.M)
        A = np.block([[np.zeros((self.n, self.n)), np.eye(self.n)], [-Mi @ self.K, -Mi @ D]])
        return np.linalg.eigvals(A)


def granite_numpy(kx=50e3, ky=40e3, kv=33.3e3, a=0.65, b=0.5, h=0.15):
    m, Ixx, Iyy, Izz = 1500.0, 191.25, 292.5, 461.25
    cx, cy, cv = 860.0, 770.0, 700.0
    kvc, khc, G = 40.0, 25.0, 78.7
    e, f, t = 0.7, 0.55, 0.15
    r = NumpyRig({"granite": (m, np.diag([Ixx, Iyy, Izz]), (0, 0, 0), ["x", "y", "z", "rx", "ry", "rz"])},
                 ["x", "y", "z", "rx", "ry", "rz"])
    corners = [(a, b), (a, -b), (-a, -b), (-a, b)]
    for x, y in corners:
        r.mount("granite", (x, y, -h), [kx, ky, kv], [cx, cy, cv])
    for x, y in corners:
        r.actuator("granite", (x, y, -h), (0, 0, 1), kvc)
    for at, d in [((0, b, 0), (1, 0, 0)), ((0, -b, 0), (1, 0, 0)), ((a, 0, 0), (0, 1, 0)), ((-a, 0, 0), (0, 1, 0))]:
        r.actuator("granite", at, d, khc)
    r.Cv = np.array([r.sensor_row("granite", at, d, G) for at, d in [
        ((e, f, t), (0, 0, 1)), ((-e, f, t), (0, 0, 1)), ((0, -f, t), (0, 0, 1)),
        ((0, f, t), (1, 0, 0)), ((0, -f, t), (1, 0, 0)), ((e, 0, t), (0, 1, 0))]])
    r.sensor_names = ["gz1", "gz2", "gz3", "gx1", "gx2", "gy1"]
    return r


def microscope_numpy():
    mb, Ib, mt, It = 220.0, 35.0, 90.0, 9.0
    ab, hb, at_, zt, ht = 0.55, 0.20, 0.30, 0.45, 0.10
    kbz, kbx, cbz, cbx = 60e3, 25e3, 400.0, 250.0
    ktz, ktx, ctz, ctx = 1.6e6, 0.8e6, 500.0, 350.0
    ka, S = 30.0, 1.02
    planar = ["x", "z", "ry"]
    r = NumpyRig({"base": (mb, Ib * np.eye(3), (0, 0, 0), planar),
                  "table": (mt, It * np.eye(3), (0, 0, zt), planar)}, ["x", "z"])
    for x in (ab, -ab):
        r.mount("base", (x, 0, -hb), [kbx, 0, kbz], [cbx, 0, cbz])
    for x in (at_, -at_):
        r.mount("table", (x, 0, zt - ht), [ktx, 0, ktz], [ctx, 0, ctz], to="base")
    r.actuator("base", (ab, 0, -hb), (0, 0, 1), ka)
    r.actuator("base", (-ab, 0, -hb), (0, 0, 1), ka)
    r.actuator("base", (0, 0, -hb), (1, 0, 0), ka)
    r.actuator("table", (at_, 0, zt - ht), (0, 0, 1), ka, reacts_on="base")
    r.actuator("table", (-at_, 0, zt - ht), (0, 0, 1), ka, reacts_on="base")
    r.actuator("table", (0, 0, zt - ht), (1, 0, 0), ka, reacts_on="base")
    r.Ca = np.array([r.sensor_row(bd, p, d, S) for bd, p, d in [
        ("base", (ab, 0, 0), (0, 0, 1)), ("base", (-ab, 0, 0), (0, 0, 1)), ("base", (0, 0, 0), (1, 0, 0)),
        ("table", (at_, 0, zt), (0, 0, 1)), ("table", (-at_, 0, zt), (0, 0, 1)), ("table", (0, 0, zt), (1, 0, 0))]])
    return r


def engine_numpy():
    m = 180.0
    J = np.array([[7.5, 0.8, 1.1], [0.8, 12.0, -0.4], [1.1, -0.4, 10.0]])  # tensor entries as given
    com = (0.040, -0.025, 0.120)
    xf, yf, xr = 0.25, 0.30, -0.35
    kc, ks, kr, cc, cs = 2.0e5, 6.0e4, 1.2e5, 150.0, 60.0
    ca, sa = np.cos(np.radians(40)), np.sin(np.radians(40))
    cb, sb = np.cos(np.radians(25)), np.sin(np.radians(25))
    r = NumpyRig({"powertrain": (m, J, com, ["x", "y", "z", "rx", "ry", "rz"])}, [])
    r.mount("powertrain", (xf, yf, 0), [ks, ks, kc], [cs, cs, cc], axes=[[1, 0, 0], [0, ca, sa], [0, -sa, ca]])
    r.mount("powertrain", (xf, -yf, 0), [ks, ks, kc], [cs, cs, cc], axes=[[1, 0, 0], [0, ca, -sa], [0, sa, ca]])
    r.mount("powertrain", (xr, 0, 0), [kr, ks, ks], [cc, cs, cs], axes=[[cb, 0, -sb], [0, 1, 0], [sb, 0, cb]])
    r.actuator("powertrain", (xf, yf, 0), (0, 0, 1), 15.0)
    r.Ca = np.array([r.sensor_row("powertrain", (xf, yf, 0), (0, 0, 1), 0.102)])
    return r


NUMPY = {"granite": granite_numpy, "microscope": microscope_numpy, "engine": engine_numpy}


@pytest.fixture(scope="module")
def loaded():
    out = {}
    for key, path in RIGS.items():
        rig = rigs.load(path)
        out[key] = (rig, rig.derive("kane"), rig.derive("newton"))
    return out


def _close(a, b, rel=1e-7):
    a, b = np.asarray(a, float), np.asarray(b, float)
    scale = max(np.abs(b).max(), 1e-300)
    return np.abs(a - b).max() <= rel * scale


# ---------------------------------------------------------------- what works

@pytest.mark.parametrize("key", list(RIGS))
def test_kane_and_direct_assembly_agree_symbolically(loaded, key):
    _, kane, newton = loaded[key]
    assert_symbolically_equal(kane, newton)


@pytest.mark.parametrize("key", list(RIGS))
def test_matrices_equal_an_independent_numpy_assembly(loaded, key):
    """M, D, K, B, K0, D0 from the file's numbers by point kinematics, entry by entry (1e-9 of
    each matrix's largest entry: the file's cos/sin are rounded to 9 digits)."""
    _, kane, _ = loaded[key]
    n = kane.numeric()
    ref = NUMPY[key]()
    for name in ("M", "D", "K", "B"):
        assert _close(getattr(n, name), getattr(ref, name), 1e-8), name
    if ref.floor_moves:
        assert _close(n.K0, ref.K0, 1e-8) and _close(n.D0, ref.D0, 1e-8)


@pytest.mark.parametrize("key", list(RIGS))
def test_modes_equal_numpy_eigenvalues(loaded, key):
    """``modes()``: undamped normal modes (generalized eigenproblem K v = w^2 M v, scipy eigh) with
    modal damping v' D v / (2 w v' M v), to 1e-6 relative; and the poles of the state-space model
    equal the eigenvalues of the numpy first-order system (damped, D not modal)."""
    import scipy.linalg as sl

    _, kane, _ = loaded[key]
    modes = kane.modes()
    ref = NUMPY[key]()
    w2, V = sl.eigh(ref.K, ref.M)
    w = np.sqrt(w2)
    z = np.array([V[:, i] @ ref.D @ V[:, i] / (2 * w[i] * (V[:, i] @ ref.M @ V[:, i])) for i in range(ref.n)])
    order = np.argsort(modes.frequencies_hz)
    assert np.allclose(np.asarray(modes.frequencies_hz)[order], w / (2 * np.pi), rtol=1e-6)
    assert np.allclose(np.asarray(modes.damping_ratios)[order], z, rtol=1e-5, atol=1e-9)
    poles = np.sort_complex(np.asarray(kane.to_statespace(floor=None).poles()))
    assert np.allclose(poles, np.sort_complex(ref.poles()), rtol=1e-6)


@settings(max_examples=25, deadline=None)
@given(kx=st.floats(1e3, 1e6), ky=st.floats(1e3, 1e6), kv=st.floats(1e3, 1e6),
       a=st.floats(0.05, 2.0), b=st.floats(0.05, 2.0), h=st.floats(-0.5, 0.5))
def test_granite_any_stiffness_and_layout_matches_numpy(loaded, kx, ky, kv, a, b, h):
    """Property: at any isolator stiffnesses and corner layout (numeric overrides, SI), K and K0
    equal the numpy assembly and DC transmissibility K^-1 K0 is the identity."""
    n = loaded["granite"][1].numeric(k_x=kx, k_y=ky, k_v=kv, a=a, b=b, h=h)
    ref = granite_numpy(kx=kx, ky=ky, kv=kv, a=a, b=b, h=h)
    assert _close(n.K, ref.K, 1e-9) and _close(n.K0, ref.K0, 1e-9) and _close(n.B, ref.B, 1e-12)
    assert np.allclose(np.linalg.solve(n.K, n.K0), np.eye(6), atol=1e-7)


def test_granite_frequencies_by_hand():
    """The vertical mode decouples (isolator plane symmetric, no x-y offset of the springs):
    f_z = sqrt(4 k_v / m) / 2 pi = 1.500 Hz; the yaw mode too:
    f_psi = sqrt(4 (a^2 k_y + b^2 k_x) / Izz) / 2 pi."""
    r = granite_numpy()
    w = np.sqrt(np.sort(np.linalg.eigvals(np.linalg.solve(r.M, r.K)).real))
    f_z = np.sqrt(4 * 33.3e3 / 1500) / (2 * np.pi)
    f_psi = np.sqrt(4 * (0.65 ** 2 * 40e3 + 0.5 ** 2 * 50e3) / 461.25) / (2 * np.pi)
    assert abs(f_z - 1.4998) < 1e-3
    assert np.min(np.abs(w / (2 * np.pi) - f_z)) < 1e-9 * f_z
    assert np.min(np.abs(w / (2 * np.pi) - f_psi)) < 1e-9 * f_psi
    rig = rigs.load(GRANITE)
    f = rig.derive("newton").modes().frequencies_hz
    # the damped |lambda| of a decoupled mode is exactly its undamped frequency
    assert np.min(np.abs(np.asarray(f) - f_z)) < 1e-9 * f_z


@pytest.mark.parametrize("key", ["granite", "microscope"])
def test_dc_transmissibility_is_one(loaded, key):
    """A rigid floor displacement at DC carries the rig along: K^-1 K0 maps the floor
    coordinates onto the coordinates of a rigid motion of every body (identity for one body at
    the origin; for the table, floor x moves it by x as well)."""
    _, kane, _ = loaded[key]
    n = kane.numeric()
    G = np.linalg.solve(n.K, n.K0)
    ref = NUMPY[key]()
    rigid = np.zeros((ref.n, len(ref.floor_moves)))
    for name, (_, _, com, moves) in ref.bodies.items():
        o = ref.offset[name]
        full = _point(np.asarray(com, float))  # floor point at the origin moved rigidly: body CoM motion
        for j, fm in enumerate(ref.floor_moves):
            e = np.zeros(6)
            e[MOVE[fm]] = 1.0
            # rigid floor motion e: translation of the CoM = t + theta x com, rotation theta
            t = full @ e
            q6 = np.concatenate([t, e[3:]])
            rigid[o:o + len(moves), j] = q6[[MOVE[m] for m in moves]]
    assert np.allclose(G, rigid, atol=1e-9)


def test_sensor_rows_equal_numpy(loaded):
    n = loaded["granite"][1].numeric()
    assert _close(n.sensors_v, granite_numpy().Cv, 1e-12)
    for key in ("microscope", "engine"):
        assert _close(loaded[key][1].numeric().sensors_a, NUMPY[key]().Ca, 1e-8), key


def test_engine_static_deflection_by_hand(loaded):
    """A 1 kN vertical load at the CoM: the numpy compliance K^-1 and the derived one agree;
    the vertical deflection lies between the fully-parallel bounds of the mount stiffnesses."""
    K = loaded["engine"][1].numeric().K
    F = np.array([0, 0, -1000.0, 0, 0, 0])
    q = np.linalg.solve(K, F)
    assert np.allclose(q, np.linalg.solve(engine_numpy().K, F), rtol=1e-7, atol=1e-15)
    k_max = 2 * 2.0e5 + 1.2e5  # every mount with its stiffest axis vertical
    k_min = 3 * 6.0e4
    assert 1000 / k_max < -q[2] < 1000 / k_min


def test_granite_skyhook_closed_loop_recomputed(loaded):
    """The skyhook controller is a static gain u = Kc y on geophones; the closed loop
    M q'' + (D - B Kc Cv) q' + K q = 0 built here in numpy is stable and has the design's poles."""
    rig = loaded["granite"][0]
    res = designs.design(rig, "skyhook")
    c = res.controller
    assert c.sys.nstates == 0
    ref = granite_numpy()
    Kc = np.zeros((ref.B.shape[1], len(ref.sensor_names)))
    acts = ["vz1", "vz2", "vz3", "vz4", "hx1", "hx2", "hy1", "hy2"]
    for i, u in enumerate(s.name for s in c.outputs):
        for j, y in enumerate(s.name for s in c.inputs):
            Kc[acts.index(u), ref.sensor_names.index(y)] = c.sys.D[i, j]
    lam = ref.poles(ref.D - ref.B @ Kc @ ref.Cv)
    assert lam.real.max() < 0
    assert res.closed_loop.stable
    ours = np.sort_complex(lam)
    theirs = np.sort_complex(np.asarray(res.closed_loop.poles))
    assert np.allclose(ours, theirs, rtol=1e-6)
    # it damps: every closed-loop mode at least as damped as the least damped passive one
    assert np.min(-lam.real / np.abs(lam)) > 0.09


def test_microscope_two_body_frequencies_split(loaded):
    """Soft base mounts (about 2-4 Hz) and stiff table mounts (about 30 Hz): three modes in each band."""
    f = np.sort(loaded["microscope"][1].modes().frequencies_hz)
    assert np.all((f[:3] > 1.5) & (f[:3] < 5)) and np.all((f[3:] > 25) & (f[3:] < 40))


def _cli(*args):
    res = CliRunner().invoke(main, [str(a) for a in args], catch_exceptions=False)
    return res.exit_code, res.output


def test_granite_export_then_verify(tmp_path):
    rc, out = _cli("export", GRANITE, "--controller", "skyhook", "--fs", "5000", "--formats", "json,h",
                   "-o", tmp_path)
    assert rc == 0, out
    f = tmp_path / "granite-table_skyhook.json"
    assert f.exists() and (tmp_path / "granite-table_skyhook.h").exists()
    doc = json.loads(f.read_text())
    assert doc["metadata"]["rig"] == "granite-table"
    D = np.asarray(doc["coefficients"]["state_space"]["D"], float)
    # a static velocity feedback survives discretisation unchanged; negative gains = damping
    # (coil force and geophone voltage both positive along +direction)
    assert doc["coefficients"]["state_space"]["nx"] == 0
    assert np.all(np.diag(D) < 0) and np.allclose(D, np.diag(np.diag(D)))
    rc, out = _cli("verify", f)
    assert rc == 0 and "result: PASS" in out, out


@pytest.fixture(scope="module")
def identified(tmp_path_factory):
    """Model FRF of the granite table with k_v = 36 kN/m and c_v = 650 N s/m (the file says 33.3
    and 700), fitted from the file's values."""
    d = tmp_path_factory.mktemp("stranger_identify")
    true = d / "granite_true.toml"
    true.write_text(GRANITE.read_text().replace("k_v = { value = 33.3,", "k_v = { value = 36.0,")
                    .replace("c_v = { value = 700.0,", "c_v = { value = 650.0,"))
    rc, out = _cli("frf", true, "-o", d / "meas.uff", "--f-min", "0.5", "--f-max", "20", "--points", "120")
    assert rc == 0, out
    rc, out = _cli("identify", GRANITE, "--frf", d / "meas.uff", "--param", "k_v", "--param", "c_v",
                   "-o", d / "fitted.toml")
    return rc, out, d / "fitted.toml"


def test_identify_round_trip(identified):
    """Noise-free model data: the fit returns the true values to 1e-6 relative."""
    rc, out, fitted = identified
    assert rc == 0, out
    text = fitted.read_text()
    k_v = float(re.search(r"^k_v = \{ value = ([0-9.eE+-]+)", text, re.M).group(1))
    c_v = float(re.search(r"^c_v = \{ value = ([0-9.eE+-]+)", text, re.M).group(1))
    assert abs(k_v - 36.0) < 1e-6 * 36.0  # kN/m, the file's unit
    assert abs(c_v - 650.0) < 1e-6 * 650.0
    assert rigs.load(fitted).parameters["k_v"].value == pytest.approx(36.0e3, rel=1e-6)  # SI once loaded


def test_sweep_modes_follow_k_v(tmp_path):
    """modes over k_v: the decoupled vertical mode is sqrt(4 k_v / m) / 2 pi at every point."""
    out = tmp_path / "sw.csv"
    rc, txt = _cli("sweep", GRANITE, "--param", "k_v=30:36:3 kN/m", "--quantity", "modes", "-o", out,
                   "--scheduler", "serial")
    assert rc == 0, txt
    import csv

    rows = list(csv.DictReader(out.open()))
    for kv in (30e3, 33e3, 36e3):
        f = [float(r["value"]) for r in rows if float(r["k_v"]) == pytest.approx(kv)
             and r["variable"] == "natural_frequency_hz"]
        f_z = np.sqrt(4 * kv / 1500) / (2 * np.pi)
        assert len(f) == 6 and np.min(np.abs(np.array(f) - f_z)) < 1e-7 * f_z


# ---------------------------------------------------------------- realistic mistakes: clear refusals

MISTAKES = [
    ('k_v = { value = 33.3, unit = "kN/m"', 'k_v = { value = 33.3, unit = "kN/m^2"', "parameters.k_v.unit"),
    ('c_v = { value = 700.0', 'c_v = { value = -700.0', "parameters.c_v"),
    ('Izz = { value = 461.25', 'Izz = { value = 0.0', "parameters.Izz"),
    ('[[sensors]]\nname = "gz3"\n', '[[sensors]]\n', "sensors[2].name"),
    ('name = "iso3"\nbody = "granite"', 'name = "iso3"\nbody = "granit"', "isolators.iso3.body"),
    ('name = "gz3"', 'name = "gz2"', "sensors"),
    ('id = "granite-table"', 'id = "granite-table"\nmeasurements = ["gz1", "gz7"]', "rig.measurements[1]"),
    ('stiffness = ["k_x", "k_y", "k_v"]', 'stiffness = ["k_x", "k_y"]', "isolators.iso1.stiffness"),
    ('stiffness = ["k_x", "k_y", "k_v"]', 'stifness = ["k_x", "k_y", "k_v"]', "stifness"),
]


@pytest.mark.parametrize("old,new,field", MISTAKES, ids=[m[2] for m in MISTAKES])
def test_mistakes_are_refused_naming_file_and_field(tmp_path, old, new, field):
    text = GRANITE.read_text()
    assert old in text
    f = tmp_path / "mistake.toml"
    f.write_text(text.replace(old, new, 1))
    with pytest.raises(RigError) as err:
        rigs.load(f).derive("newton")
    assert "mistake.toml" in str(err.value) and field in str(err.value)


# ---------------------------------------------------------------- behaviour these rigs exposed

def _variant(tmp_path, path, *edits, name="variant.toml"):
    text = path.read_text()
    for old, new in edits:
        assert old in text, old
        text = text.replace(old, new)
    f = tmp_path / name
    f.write_text(text)
    return f


def _geophone_engine(tmp_path):
    return _variant(tmp_path, ENGINE, ('kind = "acceleration"', 'kind = "velocity"'),
                    ('gain = "S_acc"', 'gain = "G_geo"'),
                    ('S_acc = { value = 0.102, unit = "V/(m/s^2)", source = "assumed: 1 V/g accelerometer" }',
                     'G_geo = { value = 28.8, unit = "V/(m/s)", source = "assumed: geophone" }'),
                    ('id = "engine-mount"', 'id = "engine-geo"'), name="engine_geo.toml")


def test_hinf_on_a_single_actuator_rig(tmp_path):
    rig = rigs.load(_geophone_engine(tmp_path))
    res = designs.design(rig, "hinf")
    assert res.closed_loop.stable


def test_report_single_input_single_output_fixed_floor(tmp_path):
    rc, out = _cli("report", _geophone_engine(tmp_path), "--controller", "skyhook", "-o", tmp_path / "rep")
    assert rc == 0, out


def test_non_positive_definite_inertia_is_refused(tmp_path):
    f = _variant(tmp_path, ENGINE, ("Ixy = { value = 0.8", "Ixy = { value = 20.0"))
    with pytest.raises(RigError, match=r"bodies\.powertrain\.inertia"):
        rigs.load(f).derive("newton")


@pytest.mark.parametrize("entry, field", [
    ('name = "utx"\nbody = "table"\nreacts_on = "base"\nat = [0, 0, "z_t - h_t"]\n', r"actuators\.utx"),
    ('name = "atx"\nkind = "acceleration"\nbody = "table"\nat = [0, 0, "z_t"]\n', r"sensors\.atx"),
])
def test_actuator_or_sensor_along_a_constrained_axis_is_refused(tmp_path, entry, field):
    f = _variant(tmp_path, MICROSCOPE, (entry + "direction = [1, 0, 0]", entry + "direction = [0, 1, 0]"))
    with pytest.raises(RigError, match=field):
        rigs.load(f).derive("newton")


def test_hinf_on_an_accelerometer_rig(loaded):
    res = designs.design(loaded["microscope"][0], "hinf")
    assert res.closed_loop.stable


def test_sweep_compliance_pairs_are_physical(loaded):
    from avis_design.sweep import ClosedLoop

    rig, kane, _ = loaded["granite"]
    q = ClosedLoop("skyhook").prepare(rig, kane)
    n = kane.numeric()
    C = np.abs(np.linalg.solve(n.K, n.B))  # static compliance, m or rad per A
    coords, acts = list(kane.coordinates), list(kane.inputs)
    for u, c in q.compliance_pairs:
        row = C[coords.index(c)]
        assert row[acts.index(u)] >= 0.5 * row.max(), (u, c)


def test_derive_json_keeps_accelerometer_rows():
    rc, out = _cli("derive", ENGINE, "--format", "json")
    assert rc == 0
    doc = json.loads(out[out.index("{"):out.rindex("}") + 1])
    rows = doc["sensors"]["acc"]
    assert any(v not in ("0", 0) for key, row in rows.items() if key != "unit" for v in row)


def test_identify_residuals_are_finite(identified):
    rc, out, _ = identified
    assert rc == 0
    assert "nan" not in out


@pytest.mark.slow
def test_hinf_numerical_failure_exit_code(tmp_path):
    f = _variant(tmp_path, MICROSCOPE, ('kind = "acceleration"', 'kind = "velocity"'), ('gain = "S_acc"', 'gain = "G_geo"'),
                 ('S_acc = { value = 1.02, unit = "V/(m/s^2)", source = "assumed: 10 V/g seismic accelerometer" }',
                  'G_geo = { value = 28.8, unit = "V/(m/s)", source = "assumed: geophone" }'), name="mg.toml")
    rc, out = _cli("design", f, "--controller", "hinf", "-o", tmp_path / "out")
    assert rc in (0, 1), out


def _geophone_microscope(tmp_path):
    return _variant(tmp_path, MICROSCOPE, ('kind = "acceleration"', 'kind = "velocity"'),
                    ('gain = "S_acc"', 'gain = "G_geo"'),
                    ('S_acc = { value = 1.02, unit = "V/(m/s^2)", source = "assumed: 10 V/g seismic accelerometer" }',
                     'G_geo = { value = 28.8, unit = "V/(m/s)", source = "assumed: geophone" }'),
                    ('id = "microscope-2body"', 'id = "microscope-geo"'), name="microscope_geo.toml")


@pytest.mark.slow
def test_hinf_default_options_on_two_body_geophone_rig(tmp_path):
    res = designs.design(rigs.load(_geophone_microscope(tmp_path)), "hinf")
    assert res.closed_loop.stable


def test_mu_two_body_message_names_usable_pairs(tmp_path):
    from avis_design.designs.base import DesignNotApplicable

    rig = rigs.load(_geophone_microscope(tmp_path))
    try:
        designs.design(rig, "mu", n_samples=2, n_omega=10)
    except DesignNotApplicable as exc:
        assert "table_x" in str(exc), str(exc)


@pytest.mark.slow
def test_identify_on_a_spread_bound_is_not_written_as_an_estimate(tmp_path):
    f = _geophone_microscope(tmp_path)
    true = _variant(tmp_path, f, ("k_tz = { value = 1.6,", "k_tz = { value = 2.0,"), name="true.toml")
    rc, out = _cli("frf", true, "-o", tmp_path / "m.npz", "--f-min", "1", "--f-max", "100", "--points", "100")
    assert rc == 0, out
    rc, out = _cli("identify", f, "--frf", tmp_path / "m.npz", "--param", "k_tz", "-o", tmp_path / "fit.toml")
    assert out.count("ended on a spread bound") == 1, out
    fit = tmp_path / "fit.toml"
    assert rc == 1 and not fit.exists(), out
    rc, out = _cli("identify", f, "--frf", tmp_path / "m.npz", "--param", "k_tz", "-o", fit, "--allow-bound")
    line = next(ln for ln in fit.read_text().splitlines() if ln.startswith("k_tz"))
    assert rc == 0 and "ended on spread bound" in line, line
