"""Writes OpenCRG roads with PyOpenCRG (an independent implementation) for
tests/terrain_crg.rs, and the wheel tracks they hold.

usage: crg_write.py OUT_DIR V_RIGHT V_LEFT

For each data format (KRBI, KDBI, LRFI, LDFI) it writes OUT_DIR/road-FMT.crg
from the same grid, then reads the file back with PyOpenCRG and writes the
two tracks at v = V_RIGHT and V_LEFT, linearly interpolated in v, to
OUT_DIR/road-FMT.json. Also writes curved.crg (a heading channel) and
gap.crg (a missing value on the right track at u = 4.0 m).
"""
import json
import sys

import numpy as np
import pyopencrg as crg

out, v_right, v_left = sys.argv[1], float(sys.argv[2]), float(sys.argv[3])
u_inc, length, width, v_inc = 0.05, 30.0, 3.0, 0.25
nu = int(round(length / u_inc)) + 1
u = np.arange(nu) * u_inc
v = -width / 2 + np.arange(int(round(width / v_inc)) + 1) * v_inc
U, V = np.meshgrid(u, v, indexing="ij")
z = 0.01 * np.sin(2 * np.pi * U / 3.7) + 0.004 * V + 0.002 * np.cos(2 * np.pi * U / 1.3 + V)


def tracks(road):
    zz = np.asarray(road.z)
    vv = np.asarray(road.v)
    return [[float(np.interp(t, vv, row)) for row in zz] for t in (v_right, v_left)]


for fmt in ("KRBI", "KDBI", "LRFI", "LDFI"):
    path = f"{out}/road-{fmt}.crg"
    crg.CrgRoad(z, u_inc, v, comments=[f"pyopencrg test road, {fmt}"]).save(path, fmt=fmt)
    back = crg.read(path)
    right, left = tracks(back)
    with open(f"{out}/road-{fmt}.json", "w") as f:
        json.dump({"u0": float(back.u_start), "du": float(back.u_inc), "right": right, "left": left}, f)

heading = 0.02 * np.sin(np.arange(nu - 1) * u_inc / 5.0)
crg.CrgRoad(z, u_inc, v, heading=heading, comments=["curved"]).save(f"{out}/curved.crg", fmt="KDBI")
gap = z.copy()
k = int(round(4.0 / u_inc))
j = int(np.searchsorted(v, v_right))  # the section just left of the right track
gap[k, j] = np.nan
crg.CrgRoad(gap, u_inc, v, comments=["gap"]).save(f"{out}/gap.crg", fmt="LDFI")
