"""Reference implementation of the AMSIP index, one configuration at a time (docs/spec.md section 1).

This module is deliberately plain: it is the oracle that the fast, batched implementation is
tested against (to 1e-9 relative), and the "straightforward implementation" of the benchmark.
For every configuration it builds the Jacobians with explicit loops, takes ``np.linalg.pinv``
for J_n^+ and ``np.linalg.svd`` for the singular values, and walks over the specified points
one by one. Nothing is vectorised across configurations. It shares no code with
``amsipd.kinematics`` or ``amsipd.index`` on purpose.

Units: lengths and positions in m, joint angles ``q`` in rad (the YAML's DH angles and joint
limits are in degrees and converted here), singular values of M_i in m (per rad), V_i in m^p_i,
E and S without unit (a_i = 1 m^-p_i, eqs. 16-17), potentials v_k without unit (eqs. 9-10).

Judgement calls (documented so the fast implementation can agree or differ knowingly):

* Structural rank p_i (docs/spec.md section 1): the largest numerical rank of M_i over
  ``RANK_SAMPLES`` configurations drawn uniformly inside the joint limits with the fixed seed
  ``RANK_SEED``; a singular value counts when it exceeds ``RANK_RTOL`` times the arm's reach
  (sum of link lengths, or of |a| + |d| over the DH table). The tolerance is relative to the
  arm's size, not to the largest singular value of M_i, so that a (generically) zero M_i
  gives rank 0 rather than a rank read from round-off.
* J_n^+ is ``np.linalg.pinv(J_n)`` with numpy's default cut-off; at a singular hand Jacobian
  the result is whatever that cut-off gives (the fast implementation need not agree there).
* "Strictly inside": a point with distance exactly 0 to the surface is on the boundary, not
  inside, so it falls in band u_1 (0 <= d < dh) and gets v_1. For the union of boxes a point
  is inside when it is strictly inside at least one box; a point on a face shared by two
  touching boxes is therefore treated as a boundary point (d = 0) - no shipped scene has
  touching boxes.
* Bands are tested literally as ``(k-1)*dh <= d < k*dh`` with floating-point products, k =
  1..len(v), first match wins; d >= len(v)*dh gives 0.
"""

from __future__ import annotations

import math

import numpy as np

from ..schema.robot_scene import Potential, Robot, Scene, SceneObject

RANK_SEED = 20240601
RANK_SAMPLES = 16
RANK_RTOL = 1e-9


# --------------------------------------------------------------------------- constants


def unit_ball_volume(p: int) -> float:
    """c_p = pi^(p/2) / Gamma(p/2 + 1), the volume of the unit p-ball (eq. 14 with m -> p).

    c_0 = 1, c_1 = 2, c_2 = pi, c_3 = 4 pi / 3.
    """
    return math.pi ** (p / 2.0) / math.gamma(p / 2.0 + 1.0)


# --------------------------------------------------------------------------- kinematics


def _rot_z(angle_rad: float) -> np.ndarray:
    c, s = math.cos(angle_rad), math.sin(angle_rad)
    return np.array([[c, -s, 0.0, 0.0], [s, c, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0], [0.0, 0.0, 0.0, 1.0]])


def _rot_x(angle_rad: float) -> np.ndarray:
    c, s = math.cos(angle_rad), math.sin(angle_rad)
    return np.array([[1.0, 0.0, 0.0, 0.0], [0.0, c, -s, 0.0], [0.0, s, c, 0.0], [0.0, 0.0, 0.0, 1.0]])


def _trans(x: float, y: float, z: float) -> np.ndarray:
    t = np.eye(4)
    t[0, 3], t[1, 3], t[2, 3] = x, y, z
    return t


def _dh_transforms(robot: Robot, q: np.ndarray) -> list[np.ndarray]:
    """Homogeneous transforms T_0..T_n of the DH frames in the base frame (T_0 = identity).

    T_k = T_{k-1} Rz(q_k + theta_offset_k) Tz(d_k) Tx(a_k) Rx(alpha_k) (standard DH).
    """
    frames = [np.eye(4)]
    for k, link in enumerate(robot.dh):
        theta = float(q[k]) + math.radians(link.theta_offset_deg)
        step = _rot_z(theta) @ _trans(0.0, 0.0, link.d_m) @ _trans(link.a_m, 0.0, 0.0) @ _rot_x(
            math.radians(link.alpha_deg)
        )
        frames.append(frames[-1] @ step)
    return frames


def _check_q(robot: Robot, q) -> np.ndarray:
    q = np.asarray(q, dtype=float)
    if q.shape != (robot.n,):
        raise ValueError(f"q has shape {q.shape}, expected ({robot.n},) for robot {robot.name}")
    return q


def reference_fk(robot: Robot, q) -> np.ndarray:
    """Frame origins r_0..r_n (eq. 1), shape (n+1, m), in m; q in rad.

    Planar: frame k is the end of link k, r_k = sum_{j<=k} L_j (cos phi_j, sin phi_j) with the
    absolute angle phi_j = q_1 + ... + q_j; r_0 = (0, 0). DH: r_k is the origin of DH frame k,
    r_0 = (0, 0, 0). Row n is the hand.
    """
    q = _check_q(robot, q)
    if robot.kind == "planar":
        points = [np.zeros(2)]
        phi = 0.0
        for k, length in enumerate(robot.links_m):
            phi += float(q[k])
            points.append(points[-1] + length * np.array([math.cos(phi), math.sin(phi)]))
        return np.array(points)
    return np.array([t[:3, 3] for t in _dh_transforms(robot, q)])


def _joint_axes(robot: Robot, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Joint axes and the origins they pass through: joint j (1-based) turns about axis z_{j-1}
    through r_{j-1}. Returns (axes (n, 3), origins (n+1, 3)) in 3D (planar: z = 0, axis = e_z)."""
    if robot.kind == "planar":
        origins2 = reference_fk(robot, q)
        origins = np.zeros((robot.n + 1, 3))
        origins[:, :2] = origins2
        axes = np.tile(np.array([0.0, 0.0, 1.0]), (robot.n, 1))
        return axes, origins
    transforms = _dh_transforms(robot, q)
    origins = np.array([t[:3, 3] for t in transforms])
    axes = np.array([transforms[j][:3, 2] for j in range(robot.n)])
    return axes, origins


def reference_jacobian(robot: Robot, q, frame: int) -> np.ndarray:
    """Position Jacobian J_i = d r_i / d q (eq. 2) of frame ``frame``, shape (m, n), in m/rad.

    Column j (1-based) is z_{j-1} x (r_i - r_{j-1}) for j <= i (revolute joint j turns about
    axis z_{j-1} through r_{j-1}) and zero for the joints beyond frame i.
    """
    q = _check_q(robot, q)
    if not 0 <= frame <= robot.n:
        raise ValueError(f"frame {frame} is not in 0..{robot.n}")
    axes, origins = _joint_axes(robot, q)
    jac = np.zeros((3, robot.n))
    for j in range(frame):  # joint j+1 (1-based) moves frame `frame` iff j+1 <= frame
        jac[:, j] = np.cross(axes[j], origins[frame] - origins[j])
    return jac[: robot.m, :]


def null_space_projector(robot: Robot, q) -> np.ndarray:
    """N = I_n - J_n^+ J_n (eq. 3), shape (n, n), with J_n^+ = np.linalg.pinv(J_n)."""
    j_n = reference_jacobian(robot, q, robot.n)
    return np.eye(robot.n) - np.linalg.pinv(j_n) @ j_n


def avoidance_matrix(robot: Robot, q, frame: int) -> np.ndarray:
    """M_i = J_i (I_n - J_n^+ J_n) (eq. 6), shape (m, n), in m/rad."""
    return reference_jacobian(robot, q, frame) @ null_space_projector(robot, q)


# --------------------------------------------------------------------------- structural ranks


def _reach(robot: Robot) -> float:
    if robot.kind == "planar":
        return float(sum(robot.links_m))
    return float(sum(abs(link.a_m) + abs(link.d_m) for link in robot.dh))


def _compute_structural_ranks(robot: Robot) -> tuple[int, ...]:
    rng = np.random.default_rng(RANK_SEED)
    low = np.array([math.radians(j.position_limits_deg[0]) for j in robot.joints])
    high = np.array([math.radians(j.position_limits_deg[1]) for j in robot.joints])
    tol = RANK_RTOL * max(_reach(robot), 1.0)
    ranks = [0] * len(robot.amsi_points)
    for _ in range(RANK_SAMPLES):
        q = rng.uniform(low, high)
        for idx, frame in enumerate(robot.amsi_points):
            sigma = np.linalg.svd(avoidance_matrix(robot, q, frame), compute_uv=False)
            ranks[idx] = max(ranks[idx], int(np.sum(sigma > tol)))
    return tuple(ranks)


_RANKS_BY_ID: dict[int, tuple[Robot, tuple[int, ...]]] = {}
_RANKS_BY_CONTENT: dict[str, tuple[int, ...]] = {}


def structural_ranks(robot: Robot) -> tuple[int, ...]:
    """Structural ranks p_i of M_i, one per AMSI point (docs/spec.md section 1, eq. 8's p).

    The rank of M_i at a generic configuration: the largest numerical rank over
    ``RANK_SAMPLES`` seeded random configurations inside the joint limits (singular values
    above ``RANK_RTOL`` times the arm's reach in m). Computed once per robot and cached (by
    object identity, and by content for equal robots loaded twice).
    Expected: planar4 (1, 2, 1), pa10 (2, 2).
    """
    hit = _RANKS_BY_ID.get(id(robot))
    if hit is not None and hit[0] is robot:
        return hit[1]
    key = robot.model_dump_json()
    ranks = _RANKS_BY_CONTENT.get(key)
    if ranks is None:
        ranks = _compute_structural_ranks(robot)
        _RANKS_BY_CONTENT[key] = ranks
    _RANKS_BY_ID[id(robot)] = (robot, ranks)  # holding the robot keeps its id from being reused
    return ranks


# --------------------------------------------------------------------------- distance to the object


def _point_segment_distance_2d(px: float, py: float, ax: float, ay: float, bx: float, by: float) -> float:
    """Euclidean distance from (px, py) to the closed segment (ax, ay)-(bx, by), in m."""
    abx, aby = bx - ax, by - ay
    denom = abx * abx + aby * aby
    t = 0.0 if denom == 0.0 else min(1.0, max(0.0, ((px - ax) * abx + (py - ay) * aby) / denom))
    return math.hypot(px - (ax + t * abx), py - (ay + t * aby))


def _inside_polygon_even_odd(x: np.ndarray, polygon: list) -> bool:
    """Even-odd rule (ray towards +x). Only meaningful off the boundary."""
    px, py = float(x[0]), float(x[1])
    inside = False
    count = len(polygon)
    for k in range(count):
        x1, y1 = polygon[k]
        x2, y2 = polygon[(k + 1) % count]
        if (y1 > py) != (y2 > py):
            x_cross = x1 + (py - y1) * (x2 - x1) / (y2 - y1)
            if px < x_cross:
                inside = not inside
    return inside


def _box_distance(x: np.ndarray, box) -> float:
    """Euclidean distance from x to a closed axis-aligned box (0 inside or on it), in m."""
    total = 0.0
    for c, lo, hi in zip(x, box.min_m, box.max_m):
        excess = max(lo - float(c), 0.0, float(c) - hi)
        total += excess * excess
    return math.sqrt(total)


def _strictly_inside_box(x: np.ndarray, box) -> bool:
    return all(lo < float(c) < hi for c, lo, hi in zip(x, box.min_m, box.max_m))


def distance_to_object(obj: SceneObject, x) -> tuple[float, bool]:
    """(d, inside) for a point x (m): d = distance to the object's surface in m (0 if inside),
    inside = strictly inside the object (eq. 9's band u_0).

    2D: the simple polygon ``polygon_m``; d = min over edges of the point-to-segment distance,
    inside by the even-odd rule, and a point with d == 0 (on an edge) is not inside.
    3D: the union of the boxes; inside = strictly inside some box; otherwise d = min over
    boxes of the exact Euclidean distance to the box.
    """
    x = np.asarray(x, dtype=float)
    if obj.polygon_m is not None:
        poly = obj.polygon_m
        px, py = float(x[0]), float(x[1])
        d = min(
            _point_segment_distance_2d(px, py, *poly[k], *poly[(k + 1) % len(poly)]) for k in range(len(poly))
        )
        inside = d > 0.0 and _inside_polygon_even_odd(x, obj.polygon_m)
        return (0.0 if inside else d), inside
    if any(_strictly_inside_box(x, box) for box in obj.boxes):
        return 0.0, True
    return min(_box_distance(x, box) for box in obj.boxes), False


def point_potential(potential: Potential, d: float, inside: bool, penetration_only: bool = False) -> float:
    """a(s_ij) of eq. 9: v_0 inside; v_k if (k-1) dh <= d < k dh (k = 1..n_k); else 0.

    With ``penetration_only`` (the hand link, docs/spec.md section 1): v_0 inside, else 0.
    """
    if inside:
        return float(potential.v0)
    if penetration_only:
        return 0.0
    for k in range(1, len(potential.v) + 1):
        if (k - 1) * potential.dh_m <= d < k * potential.dh_m:
            return float(potential.v[k - 1])
    return 0.0


def specified_points(robot: Robot, q) -> list[tuple[np.ndarray, bool]]:
    """The specified points s_ij (m) with their penetration_only flag, in YAML order.

    Per segment from_frame -> to_frame: per_link points at fractions (j - 0.5)/per_link,
    j = 1..per_link, from r_from to r_to.
    """
    r = reference_fk(robot, q)
    n_pts = robot.specified_points.per_link
    out = []
    for seg in robot.specified_points.links:
        a, b = r[seg.from_frame], r[seg.to_frame]
        for j in range(1, n_pts + 1):
            f = (j - 0.5) / n_pts
            out.append((a + f * (b - a), seg.penetration_only))
    return out


def reference_potential(robot: Robot, scene: Scene, q) -> float:
    """U = sum_ij a(s_ij) (eq. 10), no unit."""
    total = 0.0
    for point, penetration_only in specified_points(robot, q):
        d, inside = distance_to_object(scene.object, point)
        total += point_potential(scene.potential, d, inside, penetration_only)
    return total


# --------------------------------------------------------------------------- the index


def reference_index(robot: Robot, scene: Scene, q) -> dict:
    """AMSI, potential and AMSIP at one configuration q (rad).

    V_i = c_{p_i} sigma_1 ... sigma_{p_i} over the p_i largest singular values of
    M_i = J_i (I - J_n^+ J_n) (eqs. 6, 13-15; J_n^+ by np.linalg.pinv, sigma by np.linalg.svd),
    V_i = 0 for a point of structural rank 0; E = sum_i V_i a_i with a_i = 1 m^-p_i
    (eqs. 16-17); U by eqs. 9-10; S = E + U (eq. 19).

    Returns {"E": float, "U": float, "S": float, "V": [V_i per AMSI point, in m^p_i]}.
    """
    q = _check_q(robot, q)
    ranks = structural_ranks(robot)
    j_n = reference_jacobian(robot, q, robot.n)
    n_proj = np.eye(robot.n) - np.linalg.pinv(j_n) @ j_n  # eq. 3
    volumes = []
    for frame, p in zip(robot.amsi_points, ranks):
        if p == 0:
            volumes.append(0.0)
            continue
        m_i = reference_jacobian(robot, q, frame) @ n_proj  # eq. 6
        sigma = np.linalg.svd(m_i, compute_uv=False)  # descending
        volumes.append(unit_ball_volume(p) * float(np.prod(sigma[:p])))  # eqs. 13-15
    e = float(sum(volumes))  # eqs. 16-17, a_i = 1
    u = reference_potential(robot, scene, q)  # eqs. 9-10
    return {"E": e, "U": u, "S": e + u, "V": volumes}  # eq. 19


def reference_index_many(robot: Robot, scene: Scene, qs) -> list[dict]:
    """reference_index for each row of qs (shape (k, n), rad): a plain Python loop."""
    return [reference_index(robot, scene, q) for q in qs]
