"""ROS-free haptic renderer: dental drill (spherical burr on a cylindrical shaft) vs a scene.

Scheme (see the virtual environment section of the top-level README):

* Burr - god-object (proxy). The proxy is the burr centre constrained to stay at distance
  >= burr radius from every surface; it goes to the free point nearest the device TCP on the
  offset planes of the features it touches (warm-started from the previous cycle, several at
  once in a concave fossa), in moves shorter than half the burr radius, and slides on touched
  surfaces (``_geometry_kernels.solve_proxy``). The force is a spring-damper between proxy and TCP,
  ``k (p - x) - b (v . n) n``; it is continuous as the tool slides (the proxy moves
  continuously) and never pops through a thin wall or cusp.
* Shaft - penalty from FCL: a ``fcl.Cylinder`` placed on the proxy, collided with the FCL
  geometry of each object (half-space/box/sphere exact, mesh BVH with the libccd solver);
  each contact adds ``k depth n`` at its contact point, which gives the torque about the TCP.
* Passivity - a time-domain passivity observer/controller (Hannaford and Ryu 2002) on the
  linear port: the energy absorbed by the environment during a contact, -sum(F_prev . dx)
  (exact for a zero-order-hold force), must stay >= 0; when it would go negative by the end of
  the cycle an adaptive damping ``-alpha v`` removes the excess.

The numeric part of a cycle runs in two numba kernels (:mod:`._render_kernels`) around the FCL
query, which stays in Python.
"""

from __future__ import annotations

from dataclasses import dataclass
import math

import fcl
import numpy as np

from haptic_common.parameter_spec import NodeParameters, spec_defaults

from . import _geometry_kernels as geometry
from . import _render_kernels as kern
from .scene import Box, HalfSpace, Mesh, Scene, Sphere

VIRTUAL_ENV_NODE_PARAMETERS = NodeParameters.from_package('virtual_env',
                                                         'virtual_env_node_parameters.yaml')
"""Every parameter of virtual_env_node (the tool's and the limits' defaults among them)."""


@dataclass(frozen=True)
@spec_defaults(VIRTUAL_ENV_NODE_PARAMETERS)
class Tool:
    """Dental drill: spherical burr (centre = TCP) on a cylindrical shaft along tool +z
    (defaults, units and sources: the node's parameters of the same names)."""

    burr_radius: float  # m
    shaft_radius: float  # m, the burr neck
    shaft_length: float  # m, from the burr centre up the tool +z axis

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
@spec_defaults(VIRTUAL_ENV_NODE_PARAMETERS)
class RenderSettings:
    """Limits and options of the renderer (the first four: node parameters, defaults there)."""

    max_force: float  # N, magnitude clamp of the output force
    max_torque: float  # N m, magnitude clamp of the output torque
    passivity: bool  # time-domain passivity observer/controller on the linear port
    max_passivity_damping: float  # N s/m, cap of the adaptive damping
    max_iterations: int = 8  # proxy solver iterations per cycle
    tolerance: float = 1e-7  # m, contact and convergence tolerance of the proxy solver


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
        self._out = np.zeros(kern.OUT_SIZE)
        self._state = np.zeros(kern.STATE_SIZE)
        self._features = np.full((geometry.MAX_PLANES, 2), -1, dtype=np.int64)
        self._params = self._pack_params()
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
        self.render(far, np.eye(3), np.zeros(3))
        scratch = np.zeros(kern.STATE_SIZE)  # in case far away is inside an object
        kern.finish_cycle(
            far, far, 0.001, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0, 0.0, scratch, np.zeros(6),
            self.contact_normals, self._params,
        )  # fmt: skip
        self.reset()
        self.clearance(far)

    def _pack_params(self) -> np.ndarray:
        tool, st = self.tool, self.settings
        prm = np.zeros(kern.PARAMS_SIZE)
        prm[kern.P_BURR_RADIUS] = tool.burr_radius
        prm[kern.P_S_MAX] = self._s_max
        prm[kern.P_TOLERANCE] = st.tolerance
        prm[kern.P_MAX_ITERATIONS] = st.max_iterations
        prm[kern.P_SHAFT_MID] = self._shaft_mid
        prm[kern.P_SHAFT_HALF] = 0.5 * self._shaft_len
        prm[kern.P_SHAFT_RADIUS] = tool.shaft_radius
        prm[kern.P_PASSIVITY] = 1.0 if st.passivity else 0.0
        prm[kern.P_MAX_PASSIVITY_DAMPING] = st.max_passivity_damping
        prm[kern.P_MAX_FORCE] = st.max_force
        prm[kern.P_MAX_TORQUE] = st.max_torque
        return prm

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
        self._fcl_objects = []  # (object index, kind, fcl object)
        bounds = []  # per object, for the shaft's broad phase (see _render_kernels)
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
            self._fcl_objects.append((i, kind, obj))
            if lo is None:
                bounds.append([kern.SHAFT_HALFSPACE, *o.normal, o.offset, 0.0, 0.0])
            else:
                bounds.append([kern.SHAFT_BOUNDED, *lo, *hi])
        self._object_bounds = np.array(bounds, dtype=np.float64).reshape(-1, 7)
        self._shaft_hits = np.zeros(len(scene.objects), dtype=np.int64)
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
        self._state[:] = 0.0
        self._features[:] = -1
        self.wrench[:] = 0.0

    @property
    def proxy(self) -> np.ndarray:
        """Proxy (burr centre) position [m], base frame (a view: copy it to keep it)."""
        return self._state[kern.S_PROXY : kern.S_PROXY + 3]

    @property
    def initialised(self) -> bool:
        return bool(self._state[kern.S_INITIALISED])

    @property
    def waiting_free(self) -> bool:
        """The tool started inside an object: no force until the burr is free."""
        return bool(self._state[kern.S_WAITING_FREE])

    @property
    def in_contact(self) -> bool:
        return bool(self._state[kern.S_IN_CONTACT])

    @property
    def penetration_depth(self) -> float:
        """Deepest contact of the last cycle [m] (burr: proxy-TCP distance)."""
        return float(self._state[kern.S_PENETRATION])

    @property
    def n_contacts(self) -> int:
        return int(self._state[kern.S_N_CONTACTS])

    @property
    def energy(self) -> float:
        """Energy absorbed by the environment during the current contact [J]."""
        return float(self._state[kern.S_ENERGY])

    @property
    def passivity_damping(self) -> float:
        """Damping the passivity controller applied in the last cycle [N s/m]."""
        return float(self._state[kern.S_PASSIVITY_DAMPING])

    def clearance(self, point) -> tuple[float, np.ndarray, int]:
        """Burr clearance at a centre ``point``: (distance - radius, unit normal, object)."""
        d, nx, ny, nz, obj, _, _ = geometry.nearest(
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
        x = np.asarray(position, dtype=np.float64).reshape(3)
        v = np.asarray(velocity, dtype=np.float64).reshape(3)
        rot = np.ascontiguousarray(rotation, dtype=np.float64).reshape(3, 3)
        dt = float(dt)
        code = kern.begin_cycle(
            x,
            rot,
            v,
            dt,
            self._state,
            self._features,
            self._out,
            self.contact_points,
            self.contact_normals,
            self.contact_depths,
            self.contact_objects,
            self.wrench,
            self._shaft_hits,
            self._object_bounds,
            self._stiffness,
            self._damping,
            self._params,
            *self._geo,
        )
        if code == kern.REJECTED:
            return None
        if code == kern.WAITING_FREE:
            return self.wrench
        sfx = sfy = sfz = stx = sty = stz = depth_max = 0.0
        nc = 0
        if code > kern.RENDERED:
            sfx, sfy, sfz, stx, sty, stz, nc, depth_max = self._shaft_wrench(x, rot, v)
        kern.finish_cycle(
            x,
            v,
            dt,
            sfx,
            sfy,
            sfz,
            stx,
            sty,
            stz,
            nc,
            depth_max,
            self._state,
            self.wrench,
            self.contact_normals,
            self._params,
        )
        return self.wrench

    def _shaft_wrench(self, x: np.ndarray, rot: np.ndarray, v: np.ndarray):
        """Penalty wrench of the shaft (FCL cylinder on the proxy) against the objects whose
        bounds it overlaps: (force xyz, torque xyz about the TCP, contacts, deepest)."""
        self._shaft.setRotation(rot)
        self._shaft.setTranslation(self._out[kern.O_SHAFT_CENTRE : kern.O_SHAFT_CENTRE + 3])
        xx, xy, xz = x.tolist()
        vx, vy, vz = v.tolist()
        fx = fy = fz = tx = ty = tz = depth_max = 0.0
        nc = int(self._state[kern.S_N_CONTACTS])  # the burr's row comes first
        first = nc
        for i, kind, fobj in self._fcl_objects:
            if not self._shaft_hits[i]:
                continue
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
                depth_max = max(depth_max, d)
        return fx, fy, fz, tx, ty, tz, nc - first, depth_max
