"""ROS-free haptic renderer: dental drill (spherical burr on a cylindrical shaft) vs a scene.

Scheme (see the package README section):

* Burr - god-object (proxy). The proxy is the burr centre constrained to stay at distance
  >= burr radius from every surface; it follows the device TCP with conservative steps shorter
  than the burr radius and slides on touched surfaces (:func:`geometry.solve_proxy`). The force
  is a spring-damper between proxy and TCP, ``k (p - x) - b (v . n) n``; it is continuous as
  the tool slides (the proxy moves continuously) and never pops through a thin wall or cusp.
* Shaft - penalty from FCL: a ``fcl.Cylinder`` placed on the proxy, collided with the FCL
  geometry of each object (half-space/box/sphere exact, mesh BVH with the libccd solver);
  each contact adds ``k depth n`` at its contact point, which gives the torque about the TCP.
* Passivity - a time-domain passivity observer/controller (Hannaford and Ryu 2002) on the
  linear port: the energy absorbed by the environment during a contact, -sum(F_prev . dx)
  (exact for a zero-order-hold force), must stay >= 0; when it would go negative by the end of
  the cycle an adaptive damping ``-alpha v`` removes the excess.
"""

from __future__ import annotations

from dataclasses import dataclass
import math

import fcl
import numpy as np

from . import geometry
from .scene import Box, HalfSpace, Mesh, Scene, Sphere


@dataclass(frozen=True)
class Tool:
    """Dental drill: spherical burr (centre = TCP) on a cylindrical shaft along tool +z."""

    burr_radius: float = 0.001  # m, 2 mm diameter round burr (ISO 010-023 sizes: 1.0-2.3 mm)
    shaft_radius: float = 0.0005  # m, burr neck (the 1.6 mm shank narrows above the head)
    shaft_length: float = 0.020  # m, from the burr centre up the tool +z axis

    def __post_init__(self):
        for name in ('burr_radius', 'shaft_radius', 'shaft_length'):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0.0):
                raise ValueError(f'Tool.{name} must be finite and > 0, got {v!r}')
        if self.shaft_radius >= self.burr_radius:
            raise ValueError('Tool.shaft_radius must be smaller than burr_radius')
        if self.shaft_length <= self.shaft_start:
            raise ValueError('Tool.shaft_length must exceed where the shaft leaves the burr')

    @property
    def shaft_start(self) -> float:
        """Height above the burr centre where the shaft leaves the burr surface [m]."""
        return math.sqrt(self.burr_radius**2 - self.shaft_radius**2)


@dataclass(frozen=True)
class RenderSettings:
    """Limits and options of the renderer."""

    max_force: float = 100.0  # N, magnitude clamp of the output force
    max_torque: float = 2.0  # N m, magnitude clamp of the output torque
    passivity: bool = True  # time-domain passivity observer/controller on the linear port
    max_passivity_damping: float = 300.0  # N s/m, cap of the adaptive damping
    max_iterations: int = 8  # proxy solver iterations per cycle
    tolerance: float = 1e-7  # m, contact and convergence tolerance of the proxy solver
    max_shaft_contacts: int = 8  # contacts reported/used for the shaft


SHAFT_MESH_CONTACTS = 16  # contacts requested from FCL for cylinder vs mesh (deepest used)
MAX_CONTACTS = 1 + 4 * 8  # burr + shaft contacts kept for markers


class Renderer:
    """Renders the reference wrench at the TCP; holds the proxy state between cycles.

    ``render`` is the hot path: no logging, and the returned wrench is an internal buffer
    (copy it to keep it). Contact data of the last cycle are in ``contact_points``,
    ``contact_normals``, ``contact_depths`` (first ``n_contacts`` rows).
    """

    def __init__(
        self, scene: Scene, tool: Tool | None = None, settings: RenderSettings | None = None
    ):
        self.scene = scene
        self.tool = tool if tool is not None else Tool()
        self.settings = settings if settings is not None else RenderSettings()
        r = self.tool.burr_radius
        self._s_max = 0.5 * r
        self._reach = r + self._s_max + 1e-6
        self._build_geometry(scene)
        self._build_fcl(scene)
        self._out = np.zeros(9)
        self._x = np.zeros(3)
        self.wrench = np.zeros(6)
        self.contact_points = np.zeros((MAX_CONTACTS, 3))
        self.contact_normals = np.zeros((MAX_CONTACTS, 3))
        self.contact_depths = np.zeros(MAX_CONTACTS)
        self.contact_objects = np.full(MAX_CONTACTS, -1, dtype=np.int64)
        self.reset()
        self._warm_up()

    def _warm_up(self) -> None:
        """Compile (or load from the numba cache) the kernels now, not in the first cycle."""
        far = np.array([1e3, 1e3, 1e3])
        geometry.solve_proxy(
            far,
            far + 1e-3,
            self.tool.burr_radius,
            self._s_max,
            self._s_max,
            self.settings.tolerance,
            1,
            self._out,
            *self._geo,
        )
        self.clearance(far)

    # ------------------------------------------------------------------ set-up
    def _build_geometry(self, scene: Scene) -> None:
        hs, sp, bx, tris, obj_hs, obj_sp, obj_bx, obj_tri = [], [], [], [], [], [], [], []
        for i, o in enumerate(scene.objects):
            if isinstance(o, HalfSpace):
                hs.append([*o.normal, o.offset])
                obj_hs.append(i)
            elif isinstance(o, Sphere):
                sp.append([*o.center, o.radius])
                obj_sp.append(i)
            elif isinstance(o, Box):
                bx.append([*o.pose.position, *o.pose.rotation.ravel(), *(0.5 * o.size)])
                obj_bx.append(i)
            elif isinstance(o, Mesh):
                t = o.vertices[o.faces].reshape(-1, 9)
                tris.append(t)
                obj_tri.append(np.full(len(t), i))
        self._hs = np.array(hs, dtype=np.float64).reshape(-1, 4)
        self._sp = np.array(sp, dtype=np.float64).reshape(-1, 4)
        self._bx = np.array(bx, dtype=np.float64).reshape(-1, 15)
        self._obj_hs = np.array(obj_hs, dtype=np.int64)
        self._obj_sp = np.array(obj_sp, dtype=np.int64)
        self._obj_bx = np.array(obj_bx, dtype=np.int64)
        if tris:
            t = np.ascontiguousarray(np.concatenate(tris))
            self._obj_tri = np.concatenate(obj_tri).astype(np.int64)
            a, b, c = t[:, 0:3], t[:, 3:6], t[:, 6:9]
            fn = np.cross(b - a, c - a)
            fn /= np.maximum(np.linalg.norm(fn, axis=1, keepdims=True), 1e-300)
            self._fnorm = np.ascontiguousarray(fn)
            self._bvh = geometry.build_bvh(t)
        else:
            t = np.zeros((0, 9))
            self._obj_tri = np.zeros(0, dtype=np.int64)
            self._fnorm = np.zeros((0, 3))
            self._bvh = (
                np.zeros((1, 3)),
                np.zeros((1, 3)),
                np.full((1, 2), -1, np.int64),
                np.zeros(1, np.int64),
                np.zeros(1, np.int64),
                np.zeros(0, np.int64),
            )
        self._tris = t
        self._stiffness = np.array([o.stiffness for o in scene.objects])
        self._damping = np.array([o.damping for o in scene.objects])
        self._geo = (
            self._hs,
            self._sp,
            self._bx,
            self._tris,
            self._fnorm,
            *self._bvh,
            self._reach,
            self._obj_hs,
            self._obj_sp,
            self._obj_bx,
            self._obj_tri,
        )

    def _build_fcl(self, scene: Scene) -> None:
        tool = self.tool
        self._shaft_len = tool.shaft_length - tool.shaft_start
        self._shaft_mid = tool.shaft_start + 0.5 * self._shaft_len
        self._shaft = fcl.CollisionObject(
            fcl.Cylinder(tool.shaft_radius, self._shaft_len), fcl.Transform()
        )
        self._fcl_objects = []  # (object index, kind, fcl object, aabb lo, aabb hi)
        for i, o in enumerate(scene.objects):
            if isinstance(o, HalfSpace):
                geom = fcl.Halfspace(np.array(o.normal), float(o.offset))
                obj = fcl.CollisionObject(geom, fcl.Transform())
                lo = hi = None
                kind = 'halfspace'
            elif isinstance(o, Sphere):
                obj = fcl.CollisionObject(fcl.Sphere(o.radius), fcl.Transform(np.array(o.center)))
                lo, hi = o.center - o.radius, o.center + o.radius
                kind = 'sphere'
            elif isinstance(o, Box):
                obj = fcl.CollisionObject(
                    fcl.Box(*o.size),
                    fcl.Transform(np.array(o.pose.rotation), np.array(o.pose.position)),
                )
                ext = np.abs(o.pose.rotation) @ (0.5 * o.size)
                lo, hi = o.pose.position - ext, o.pose.position + ext
                kind = 'box'
            else:
                bvh = fcl.BVHModel()
                bvh.beginModel(len(o.vertices), len(o.faces))
                bvh.addSubModel(np.asarray(o.vertices), np.asarray(o.faces))
                bvh.endModel()
                obj = fcl.CollisionObject(bvh, fcl.Transform())
                lo, hi = o.vertices.min(axis=0), o.vertices.max(axis=0)
                kind = 'mesh'
            if lo is not None:
                lo, hi = tuple(float(v) for v in lo), tuple(float(v) for v in hi)
            self._fcl_objects.append((i, kind, obj, lo, hi))
        self._req_bool = fcl.CollisionRequest(num_max_contacts=1, enable_contact=False)
        self._req_mesh = fcl.CollisionRequest(
            num_max_contacts=SHAFT_MESH_CONTACTS,
            enable_contact=True,
            gjk_solver_type=fcl.GJKSolverType.GST_LIBCCD,
        )
        self._req_prim = fcl.CollisionRequest(
            num_max_contacts=1, enable_contact=True, gjk_solver_type=fcl.GJKSolverType.GST_LIBCCD
        )

    # ------------------------------------------------------------------ state
    def reset(self) -> None:
        """Forget the proxy: the next pose re-initialises it (once the burr is free)."""
        self.proxy = np.zeros(3)
        self.initialised = False
        self.waiting_free = False
        self.in_contact = False
        self.penetration_depth = 0.0
        self.n_contacts = 0
        self.energy = 0.0  # J absorbed by the environment in the current contact
        self._f_prev = np.zeros(3)
        self._x_prev = np.zeros(3)
        self._have_prev = False
        self._settled = False
        self.passivity_damping = 0.0
        self.wrench[:] = 0.0

    def clearance(self, point) -> tuple[float, np.ndarray, int]:
        """Burr clearance at a centre ``point``: (distance - radius, unit normal, object)."""
        d, nx, ny, nz, obj = geometry.closest(
            float(point[0]), float(point[1]), float(point[2]), *self._geo
        )
        return d - self.tool.burr_radius, np.array([nx, ny, nz]), int(obj)

    # ------------------------------------------------------------------ hot path
    def render(
        self, position: np.ndarray, rotation: np.ndarray, velocity: np.ndarray, dt: float = 0.001
    ) -> np.ndarray | None:
        """One cycle: TCP ``position`` (3,) m, ``rotation`` (3, 3), linear ``velocity`` (3,)
        m/s at the TCP, all in the base frame; ``dt`` s since the previous cycle.

        Returns the wrench [fx, fy, fz, tx, ty, tz] (N, N m) at the TCP in the base frame, or
        ``None`` (state unchanged) when an input is not finite.
        """
        xx, xy, xz = np.asarray(position, dtype=np.float64).ravel().tolist()
        vx, vy, vz = np.asarray(velocity, dtype=np.float64).ravel().tolist()
        rot = np.asarray(rotation, dtype=np.float64)
        rl = rot.ravel().tolist()
        isf = math.isfinite
        if not (isf(xx + xy + xz) and isf(vx + vy + vz) and isf(dt) and all(isf(v) for v in rl)):
            return None
        w = self.wrench
        w[:] = 0.0
        self.n_contacts = 0
        self.penetration_depth = 0.0
        r = self.tool.burr_radius
        st = self.settings
        if not self.initialised:
            clr, _, _ = self.clearance((xx, xy, xz))
            if clr < 0.0:
                # started inside an object: no force until the burr is free (safe start)
                self.waiting_free = True
                self.in_contact = False
                self._have_prev = False
                return w
            self.proxy[:] = (xx, xy, xz)
            self.initialised = True
            self.waiting_free = False
        out = self._out
        x = self._x
        x[0], x[1], x[2] = xx, xy, xz
        step0 = self._s_max
        if self._settled and self._have_prev:
            xp = self._x_prev
            moved = math.sqrt((xx - xp[0]) ** 2 + (xy - xp[1]) ** 2 + (xz - xp[2]) ** 2)
            step0 = min(step0, max(2.0 * moved, 1e-6))
        geometry.solve_proxy(
            self.proxy, x, r, self._s_max, step0, st.tolerance, st.max_iterations, out, *self._geo
        )
        ol = out.tolist()
        px, py, pz = ol[0], ol[1], ol[2]
        self.proxy[:] = ol[0:3]
        fx = fy = fz = 0.0
        tx = ty = tz = 0.0
        obj = int(ol[6])
        ex, ey, ez = px - xx, py - xy, pz - xz
        depth = math.sqrt(ex * ex + ey * ey + ez * ez)
        nc = 0
        burr = obj >= 0 and ol[7] <= 2.0 * st.tolerance and depth > 1e-9
        self._settled = burr
        if burr:
            # burr: spring-damper between proxy and TCP, along the proxy's contact normal
            nx, ny, nz = ol[3], ol[4], ol[5]
            k = self._stiffness[obj]
            b = self._damping[obj]
            vn = vx * nx + vy * ny + vz * nz
            fx, fy, fz = k * ex - b * vn * nx, k * ey - b * vn * ny, k * ez - b * vn * nz
            fn = fx * nx + fy * ny + fz * nz
            if fn < 0.0:  # unilateral: damping must not pull the tool into the surface
                fx, fy, fz = fx - fn * nx, fy - fn * ny, fz - fn * nz
            self.contact_points[0] = (px - r * nx, py - r * ny, pz - r * nz)
            self.contact_normals[0] = (nx, ny, nz)
            self.contact_depths[0] = depth
            self.contact_objects[0] = obj
            nc = 1
            self.penetration_depth = depth
        # shaft: FCL cylinder on the proxy, penalty per contact
        ax, ay, az = rl[2], rl[5], rl[8]
        m = self._shaft_mid
        cx, cy, cz = px + m * ax, py + m * ay, pz + m * az
        h = 0.5 * self._shaft_len
        rs = self.tool.shaft_radius
        # shaft bounds (segment end points +- radius)
        slo = (
            min(cx - h * ax, cx + h * ax) - rs,
            min(cy - h * ay, cy + h * ay) - rs,
            min(cz - h * az, cz + h * az) - rs,
        )
        shi = (
            max(cx - h * ax, cx + h * ax) + rs,
            max(cy - h * ay, cy + h * ay) + rs,
            max(cz - h * az, cz + h * az) + rs,
        )
        placed = False
        for i, kind, fobj, lo, hi in self._fcl_objects:
            if lo is None:  # half-space: both segment ends above the plane by > radius?
                o = self.scene.objects[i]
                n0, n1, n2 = o.normal
                dc = n0 * cx + n1 * cy + n2 * cz - o.offset
                da = h * abs(n0 * ax + n1 * ay + n2 * az)
                if dc - da > rs:
                    continue
            elif (
                slo[0] > hi[0]
                or slo[1] > hi[1]
                or slo[2] > hi[2]
                or shi[0] < lo[0]
                or shi[1] < lo[1]
                or shi[2] < lo[2]
            ):
                continue
            if not placed:
                self._shaft.setRotation(rot)
                self._shaft.setTranslation(np.array((cx, cy, cz)))
                placed = True
            if kind == 'mesh':
                if not fcl.collide(self._shaft, fobj, self._req_bool, fcl.CollisionResult()):
                    continue
                res = fcl.CollisionResult()
                fcl.collide(self._shaft, fobj, self._req_mesh, res)
                best = None
                for c in res.contacts:
                    if best is None or abs(c.penetration_depth) > abs(best.penetration_depth):
                        best = c
                if best is None:
                    continue
                sign = 1.0  # mesh contacts: normal points from the mesh to the cylinder
                contacts = (best,)
            else:
                res = fcl.CollisionResult()
                if not fcl.collide(self._shaft, fobj, self._req_prim, res):
                    continue
                sign = -1.0  # primitive contacts: normal points from the cylinder (o1) out
                contacts = res.contacts
            k = self._stiffness[i]
            b = self._damping[i]
            for c in contacts:
                if nc >= MAX_CONTACTS:
                    break
                d = abs(c.penetration_depth)
                n = c.normal
                nx, ny, nz = sign * n[0], sign * n[1], sign * n[2]
                vn = vx * nx + vy * ny + vz * nz
                f = max(k * d - b * vn, 0.0)
                gx, gy, gz = f * nx, f * ny, f * nz
                q = c.pos
                lx, ly, lz = q[0] - xx, q[1] - xy, q[2] - xz
                fx, fy, fz = fx + gx, fy + gy, fz + gz
                tx += ly * gz - lz * gy
                ty += lz * gx - lx * gz
                tz += lx * gy - ly * gx
                self.contact_points[nc] = q
                self.contact_normals[nc] = (nx, ny, nz)
                self.contact_depths[nc] = d
                self.contact_objects[nc] = i
                nc += 1
                if d > self.penetration_depth:
                    self.penetration_depth = d
        self.n_contacts = nc
        self.in_contact = nc > 0
        # passivity observer / controller on the linear port. The force is held (ZOH) over a
        # cycle, so the energy the environment gave the device in the last cycle is exactly
        # f_prev . (x - x_prev); the observer sums what the environment absorbed during a
        # contact, and a negative sum is dissipated by damping in this cycle.
        fp = self._f_prev
        xp = self._x_prev
        if self._have_prev:
            self.energy -= fp[0] * (xx - xp[0]) + fp[1] * (xy - xp[1]) + fp[2] * (xz - xp[2])
        self.passivity_damping = 0.0
        if nc == 0:
            self.energy = 0.0
        elif st.passivity:
            # predict the energy at the end of this cycle (force held, velocity v) and damp
            # what would go negative: one step ahead of the observer
            predicted = self.energy - (fx * vx + fy * vy + fz * vz) * dt
            v2 = vx * vx + vy * vy + vz * vz
            if predicted < 0.0 and v2 > 1e-12 and dt > 0.0:
                alpha = min(-predicted / (v2 * dt), st.max_passivity_damping)
                fx, fy, fz = fx - alpha * vx, fy - alpha * vy, fz - alpha * vz
                self.passivity_damping = alpha
                if burr:  # stay unilateral: the controller may remove force, never pull in
                    nx, ny, nz = self.contact_normals[0]
                    fn = fx * nx + fy * ny + fz * nz
                    if fn < 0.0:
                        fx, fy, fz = fx - fn * nx, fy - fn * ny, fz - fn * nz
        fm = math.sqrt(fx * fx + fy * fy + fz * fz)
        if fm > st.max_force:
            s = st.max_force / fm
            fx, fy, fz = fx * s, fy * s, fz * s
        tm = math.sqrt(tx * tx + ty * ty + tz * tz)
        if tm > st.max_torque:
            s = st.max_torque / tm
            tx, ty, tz = tx * s, ty * s, tz * s
        w[0], w[1], w[2], w[3], w[4], w[5] = fx, fy, fz, tx, ty, tz
        if not (math.isfinite(fm) and math.isfinite(tm)):
            w[:] = 0.0
        fp[0], fp[1], fp[2] = w[0], w[1], w[2]
        xp[0], xp[1], xp[2] = xx, xy, xz
        self._have_prev = True
        return w
