"""pymunk's contacts and bodies read in one call each (`pymunk.batch`), as numpy arrays.

What pymunk gives per arbiter (one pair of touching shapes), checked against its source (pymunk
7.4, Munk2D's cpArbiter.c) and on packings:

- one total impulse, Σ over its contact points of n·jn + t·jt (`TOTAL_IMPULSE`, acting on body A,
  the opposite on body B); the per-point impulses (cpContact.jnAcc, .jtAcc) are in the C struct but
  neither pymunk's Python API nor pymunk.batch exposes them (only the private cffi struct behind
  `Arbiter._arbiter` holds them);
- up to two contact points (`CONTACT_COUNT`), each as a point on A's surface and one on B's
  (`POINT_A_i` lies on body A's collision outline to 1e-17, `POINT_B_i` on B's, the overlap
  between them): on a face-to-face contact they span the overlap of the two faces;
- body ids (`BODY_A_ID`, `BODY_B_ID`): pymunk's `Body.id`, a memory address, different in every
  process — never sort or sum by them (granbreak.dem.engine.loads keys bodies by a stable key).

pymunk.batch writes the float fields asked for in the order its enums declare them (7.4 declares
ANGLE before POSITION, 7.3 after), so the columns are worked out from the enum, not assumed.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pymunk.batch as pb

_FLOAT_WIDTH = {"POSITION": 2, "ANGLE": 1, "VELOCITY": 2, "ANGULAR_VELOCITY": 1, "FORCE": 2, "TORQUE": 1,
                "TOTAL_IMPULSE": 2, "TOTAL_KE": 1, "NORMAL": 2, "POINT_A_1": 2, "POINT_B_1": 2, "DISTANCE_1": 1,
                "POINT_A_2": 2, "POINT_B_2": 2, "DISTANCE_2": 1}


def _columns(enum, fields) -> dict:
    """name -> slice of the float columns pymunk.batch writes for `fields` (a flag of `enum`)."""
    out, at = {}, 0
    for member in enum:
        if member & fields and member.name in _FLOAT_WIDTH:
            out[member.name] = slice(at, at + _FLOAT_WIDTH[member.name])
            at += _FLOAT_WIDTH[member.name]
    return out


_AF = pb.ArbiterFields
ARBITER_FIELDS = (_AF.BODY_A_ID | _AF.BODY_B_ID | _AF.TOTAL_IMPULSE | _AF.CONTACT_COUNT | _AF.NORMAL
                  | _AF.POINT_A_1 | _AF.POINT_B_1 | _AF.POINT_A_2 | _AF.POINT_B_2)
_ACOL = _columns(_AF, ARBITER_FIELDS)
_N_FLOAT = sum(c.stop - c.start for c in _ACOL.values())
_BF = pb.BodyFields
BODY_FIELDS = _BF.BODY_ID | _BF.POSITION | _BF.ANGLE | _BF.VELOCITY | _BF.ANGULAR_VELOCITY
_BCOL = _columns(_BF, BODY_FIELDS)


@dataclass
class ArbiterData:
    """The touching arbiters of one step: ids (n,2) body A / B ids (pymunk `Body.id`), impulse
    (n,2) the step's total impulse on A (B gets the opposite), point_a (n,2,2) and point_b (n,2,2)
    the contact points on A's and on B's surface (the second = the first when the arbiter has one
    point), count (n,) contact points, normal (n,2) from A to B (None when not read). World
    coordinates, the space's units."""

    ids: np.ndarray
    impulse: np.ndarray
    point_a: np.ndarray
    point_b: np.ndarray
    count: np.ndarray
    normal: np.ndarray | None = None


def read_arbiters(space, buffer: pb.Buffer | None = None) -> ArbiterData:
    """The touching arbiters (at least one contact point) of the space's last step, in one
    pymunk.batch call. buffer: a pymunk.batch.Buffer to reuse (a new one when None)."""
    buf = pb.Buffer() if buffer is None else buffer
    buf.clear()
    pb.get_space_arbiters(space, ARBITER_FIELDS, buf)
    ints = np.frombuffer(buf.int_buf(), dtype=np.uintp).reshape(-1, 3)
    fl = np.frombuffer(buf.float_buf(), dtype=np.float64).reshape(-1, _N_FLOAT)
    keep = ints[:, 2] > 0
    ints, fl = ints[keep], fl[keep]
    count = ints[:, 2].astype(int)
    pa = np.stack([fl[:, _ACOL["POINT_A_1"]], fl[:, _ACOL["POINT_A_2"]]], axis=1)
    pb_ = np.stack([fl[:, _ACOL["POINT_B_1"]], fl[:, _ACOL["POINT_B_2"]]], axis=1)
    one = count == 1
    pa[one, 1] = pa[one, 0]
    pb_[one, 1] = pb_[one, 0]
    return ArbiterData(ids=ints[:, :2].copy(), impulse=fl[:, _ACOL["TOTAL_IMPULSE"]].copy(), point_a=pa,
                       point_b=pb_, count=count, normal=fl[:, _ACOL["NORMAL"]].copy())


def read_bodies(space, buffer: pb.Buffer | None = None):
    """(ids (n,), position (n,2), angle (n,), velocity (n,2), angular_velocity (n,)) of the space's
    dynamic bodies, in one pymunk.batch call (positions: the bodies' origins, world frame)."""
    buf = pb.Buffer() if buffer is None else buffer
    buf.clear()
    pb.get_space_bodies(space, BODY_FIELDS, buf)
    ids = np.frombuffer(buf.int_buf(), dtype=np.uintp).copy()
    fl = np.frombuffer(buf.float_buf(), dtype=np.float64).reshape(-1, 6)

    def col(name):
        return fl[:, _BCOL[name]].copy()

    return ids, col("POSITION"), col("ANGLE")[:, 0], col("VELOCITY"), col("ANGULAR_VELOCITY")[:, 0]
