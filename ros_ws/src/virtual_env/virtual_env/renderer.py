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

* Drilling - a scene's voxel tooth (:class:`tissue.VolumeObject`) is part of the same proxy
  query (each solid voxel a ball, :mod:`._voxel_kernels`); its carved state and the drill are
  ``Renderer.tooth`` (:class:`drilling.ToothState`), and a third kernel
  (:func:`._drill_kernels.drill_step`) cuts between the two. The shaft meets the voxels in
  :func:`._voxel_kernels.shaft_contact` instead of FCL.
* Safe start (issue 13) - the first pose after a start, a reset or a new scene places the
  proxy (``Renderer._acquire``): a free tool starts tracking; a tool found in shallow contact
  (any depth in a half-space, box or sphere: their signed distance is exact and the nearest
  face's normal is the way out; burr penetration <= ``reacquire_max_depth`` with the burr
  centre outside a mesh or the voxel tooth) gets its proxy re-found on the surface along the
  outward normal and its force ramps in (a magnitude limit growing at ``engage_force_rate``
  from 0, which any drop passes at once); any other tool is ``released``: zero force, the proxy
  follows it until the burr and the shaft are outside every object. A new renderer taking over
  from an old one (scene, tool or settings change) or a reset adds the old output, fading at
  the same rate, so the output never steps.
"""

from __future__ import annotations

from dataclasses import dataclass
import math

import fcl
import numpy as np

from haptic_common.parameter_spec import spec_defaults

from . import _drill_kernels as dkern
from . import _geometry_kernels as geometry
from . import _render_kernels as kern
from . import _voxel_kernels as vkern
from .drilling import CuttingModel, ToothState
from .node_parameters import VIRTUAL_ENV_NODE_PARAMETERS
from .scene import Box, HalfSpace, Mesh, Scene, SceneFormatError, Sphere
from .tissue import TISSUES, VolumeObject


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
    reacquire_max_depth: float  # m, deepest burr penetration re-acquired on a mesh or voxels
    engage_force_rate: float  # N/s, force ramp while engaging (torque: scaled, see below)
    max_iterations: int = 8  # proxy solver iterations per cycle
    tolerance: float = 1e-7  # m, contact and convergence tolerance of the proxy solver


SHAFT_MESH_CONTACTS = 16  # contacts requested from FCL for cylinder vs mesh (deepest used)
MAX_CONTACTS = 1 + 4 * 8  # burr + shaft contacts kept for markers

# Start states (Renderer.start_state, /diagnostics 'start_state')
WAITING = 'waiting'  # no pose since the start or a reset
RELEASED = 'released'  # found inside an object: zero force until it has left every object
ENGAGING = 'engaging'  # the force ramps in (re-acquired), an old output fades (hand-over)
TRACKING = 'tracking'  # normal rendering
# Reasons of the start events (Renderer.start_events counts them, start_reason the last)
REACQUIRED = 'reacquired_on_surface'
DEEPER_THAN_REACQUIRE_DEPTH = 'deeper_than_reacquire_max_depth'
CENTRE_INSIDE = 'burr_centre_inside_object'
NO_FREE_SURFACE_POINT = 'no_free_proxy_on_surface'
SHAFT_INSIDE = 'shaft_in_object'
LEFT_OBJECT = 'left_object'
HANDED_OVER = 'handed_over'
# re-acquired at any depth: exact signed distance, the nearest face's normal is the way out
_WALL_KINDS = (geometry.HALFSPACE, geometry.SPHERE, geometry.BOX)


class Renderer:
    """Renders the reference wrench at the TCP; holds the proxy state between cycles.

    ``render`` is the hot path: no logging, and the returned wrench is an internal buffer
    (copy it to keep it). Contact data of the last cycle are in ``contact_points``,
    ``contact_normals``, ``contact_depths`` (first ``n_contacts`` rows).
    """

    def __init__(
        self,
        scene: Scene,
        tool: Tool | None = None,
        settings: RenderSettings | None = None,
        cutting: CuttingModel | None = None,
    ):
        self.scene = scene
        self.tool = tool if tool is not None else Tool()
        self.settings = settings if settings is not None else RenderSettings()
        self.cutting = cutting if cutting is not None else CuttingModel()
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
        self._shaft_res = np.zeros(8)
        self._placed = False  # the proxy is placed (mirrors the kernel state's S_INITIALISED)
        self._released = False
        self.start_reason = ''
        self.start_events: dict[str, int] = {}
        self._output_applied = True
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
        if self.tooth is not None:  # compiles the drill kernels without touching the tooth
            ts = self.tooth
            vkern.shaft_contact(1e3, 1e3, 1e3, 0.0, 0.0, 1.0, 0.001, 0.02, 0.0005, ts.labels,
                                ts.radii, ts.brick_count, ts.brick_items, ts.vmeta,
                                self._shaft_res)  # fmt: skip
            dkern.score_cycle(self.wrench, self._state, self.contact_objects,
                              self.tooth.forbidden, np.zeros(dkern.DRILL_STATE_SIZE))  # fmt: skip
        self.reset()
        self.clearance(far)
        self.start_events.clear()
        self.start_reason = ''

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
        prm[kern.P_ENGAGE_RATE] = st.engage_force_rate
        # the torque ramps in the same time as the force: rate scaled by the clamps' ratio
        prm[kern.P_ENGAGE_TORQUE_RATE] = (st.engage_force_rate * st.max_torque
                                          / max(st.max_force, 1e-9))
        return prm

    # ------------------------------------------------------------------ set-up
    def _build_geometry(self, scene: Scene) -> None:
        hs, sp, bx, tris, obj_hs, obj_sp, obj_bx, obj_tri = [], [], [], [], [], [], [], []
        self.tooth: ToothState | None = None
        self._volume_index = -1
        n_obj = len(scene.objects)
        forbidden = [int(o.forbidden) for o in scene.objects] + [0] * len(TISSUES)
        for i, o in enumerate(scene.objects):
            if isinstance(o, VolumeObject):
                if self.tooth is not None:
                    raise SceneFormatError(f'{scene.source}: at most one volume per scene')
                # tissues are pseudo-objects n_obj .. n_obj + 3 (stiffness, damping, contacts)
                self.tooth = ToothState(o, n_obj, np.array(forbidden), self.cutting,
                                        self.tool.burr_radius)  # fmt: skip
                self._volume_index = i
            elif isinstance(o, HalfSpace):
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
        tissues = [
            (t.stiffness, t.damping)
            for t in (self.tooth.object.tissues if self.tooth is not None else ())
        ]
        self._stiffness = np.array([o.stiffness for o in scene.objects] + [k for k, _ in tissues])
        self._damping = np.array([o.damping for o in scene.objects] + [b for _, b in tissues])
        if self.tooth is not None:
            ts = self.tooth
            voxels = (ts.labels, ts.radii, ts.brick_count, ts.brick_items, ts.vmeta)
        else:
            voxels = vkern.empty_voxel_arrays()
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
            *voxels,
        )
        # the same scene as one tuple, for the drill kernel (reach taken out)
        self._geo_tuple = self._geo[:11] + self._geo[12:]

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
            elif isinstance(o, VolumeObject):
                v = o.volume
                lo = v.origin - 0.5 * v.spacing
                hi = v.origin + (np.array(v.shape) - 0.5) * v.spacing
                bounds.append([kern.SHAFT_BOUNDED, *lo, *hi])
                continue  # the shaft meets the voxels in _voxel_kernels.shaft_contact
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
    def reset(self, keep_output: bool = False) -> None:
        """Forget the proxy: the next pose places it again (safe start). With
        ``keep_output`` (a reset while a hand holds the device) the last output fades out at
        the engage rate instead of stepping to zero."""
        st = self._state
        f_prev = st[kern.S_F_PREV : kern.S_F_PREV + 3].copy()
        t_prev = st[kern.S_T_PREV : kern.S_T_PREV + 3].copy()
        st[:] = 0.0
        st[kern.S_UNOBSERVED] = 0.0 if self._output_applied else 1.0
        self._features[:] = -1
        self.wrench[:] = 0.0
        self._placed = False
        self._released = False
        if keep_output:
            self._continue_from(f_prev, t_prev)

    def set_output_applied(self, applied: bool) -> None:
        """Whether the device applies this renderer's output as rendered: the driver's
        engagement (:mod:`haptic_common.engagement`) is ``engaged``. While it is not (a
        watchdog fade, a controller or driver restart, the ramp back in) the passivity
        observer cannot see the port: the force it would integrate is not the one applied,
        and the motion meanwhile (the tool sinking into the wall while the controller was
        gone) was not driven by it. So it is credited with what the spring holds, as at a safe
        start, and the spring's release is not read as generated energy. Measured without
        this: a controller restart in contact saturated the passivity damping (300 N s/m) on
        the ramp back in, and the hand felt ~1 N of lateral chatter a cycle."""
        self._output_applied = bool(applied)
        self._state[kern.S_UNOBSERVED] = 0.0 if applied else 1.0

    @property
    def output_applied(self) -> bool:
        """The last :meth:`set_output_applied` (True until told otherwise)."""
        return self._output_applied

    def hand_over_from(self, old: Renderer) -> None:
        """Take over the output of ``old`` (a scene, tool or settings change): the last wrench
        of ``old`` is added to this renderer's and fades out at the engage rate, instead of
        stepping to zero. The start events counted so far carry over."""
        st = old._state
        self.set_output_applied(old.output_applied)
        self._continue_from(st[kern.S_F_PREV : kern.S_F_PREV + 3].copy(),
                            st[kern.S_T_PREV : kern.S_T_PREV + 3].copy())
        for reason, count in old.start_events.items():  # the node's counts go on
            self.start_events[reason] = self.start_events.get(reason, 0) + count
        if self._state[kern.S_ENGAGING]:
            self._count(HANDED_OVER)

    def _continue_from(self, force: np.ndarray, torque: np.ndarray) -> None:
        """The old output fades out at the engage rate while this renderer's ramps in."""
        st = self._state
        st[kern.S_GHOST : kern.S_GHOST + 3] = force
        st[kern.S_GHOST + 3 : kern.S_GHOST + 6] = torque
        st[kern.S_ENGAGE_CAP : kern.S_ENGAGE_CAP + 2] = 0.0
        st[kern.S_ENGAGING] = 1.0 if (np.any(force) or np.any(torque)) else 0.0

    def _count(self, reason: str) -> None:
        self.start_reason = reason
        self.start_events[reason] = self.start_events.get(reason, 0) + 1

    @property
    def start_state(self) -> str:
        """WAITING, RELEASED, ENGAGING or TRACKING (module constants)."""
        if self._released:
            return RELEASED
        if not self._placed:
            return WAITING
        return ENGAGING if self._state[kern.S_ENGAGING] else TRACKING

    @property
    def proxy(self) -> np.ndarray:
        """Proxy (burr centre) position [m], base frame (a view: copy it to keep it)."""
        return self._state[kern.S_PROXY : kern.S_PROXY + 3]

    @property
    def initialised(self) -> bool:
        return bool(self._state[kern.S_INITIALISED])

    @property
    def waiting_free(self) -> bool:
        """Released: the tool was found inside an object; no force until it has left it."""
        return self._released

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
        if not self._placed:  # a Python flag: the hot path's one extra test costs ~30 ns
            if not (np.isfinite(x).all() and np.isfinite(v).all() and np.isfinite(rot).all()
                    and math.isfinite(dt)):
                return None
            if not self._acquire(x, rot):
                return self._released_cycle(x, v, dt)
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
        tooth = self.tooth
        if tooth is not None:
            dkern.drill_step(
                x, rot, v, dt, self._state, self._out, self.wrench, self.contact_points,
                self.contact_depths, self.contact_objects, tooth.dstate, tooth.dprm,
                tooth.tissue_table, tooth.labels, tooth.radii, tooth.slot, tooth.brick_count,
                tooth.brick_items, tooth.vmeta, tooth.rigid_vmeta, tooth.ev_lin, tooth.ev_lab,
                tooth.ev_head, tooth.removed, tooth.dirty, tooth.stack, tooth.forbidden,
                self._params,
                self._geo_tuple, self._reach,
            )  # fmt: skip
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
        if tooth is not None:
            dkern.score_cycle(self.wrench, self._state, self.contact_objects, tooth.forbidden,
                              tooth.dstate)  # fmt: skip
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
        if self.tooth is not None and self._shaft_hits[self._volume_index] and nc < MAX_CONTACTS:
            f, t, d = self._shaft_voxel_wrench(x, rot, v, nc)
            if d > 0.0:
                fx, fy, fz = fx + f[0], fy + f[1], fz + f[2]
                tx, ty, tz = tx + t[0], ty + t[1], tz + t[2]
                nc += 1
                depth_max = max(depth_max, d)
        return fx, fy, fz, tx, ty, tz, nc - first, depth_max

    def _shaft_voxel_wrench(self, x, rot, v, row):
        """Penalty of the shaft against the tooth's voxels: one contact at the depth-weighted
        centre of the overlapping voxels, along their mean normal, as deep as the deepest, with
        the deepest voxel's tissue stiffness and damping. Fills contact row ``row``."""
        ts, res, tool = self.tooth, self._shaft_res, self.tool
        p = self._state[kern.S_PROXY : kern.S_PROXY + 3]
        n = vkern.shaft_contact(
            p[0], p[1], p[2], rot[0, 2], rot[1, 2], rot[2, 2], tool.shaft_start,
            tool.shaft_length, tool.shaft_radius, ts.labels, ts.radii, ts.brick_count,
            ts.brick_items, ts.vmeta, res,
        )  # fmt: skip
        if n == 0:
            return None, None, 0.0
        nrm = res[0:3]
        d = float(res[3])
        lab = int(res[7])
        k, b = ts.tissue_table[lab, 0], ts.tissue_table[lab, 1]
        f = max(k * d - b * float(nrm @ v), 0.0) * nrm
        q = res[4:7] + (0.5 * ts.volume.spacing) * nrm  # about on the voxels' surface
        t = np.cross(q - x, f)
        self.contact_points[row] = q
        self.contact_normals[row] = nrm
        self.contact_depths[row] = d
        self.contact_objects[row] = len(self.scene.objects) + lab - 1
        return f, t, d

    # ------------------------------------------------------------------ safe start
    def _inside_mesh(self, p: np.ndarray) -> int:
        return geometry.inside_mesh(float(p[0]), float(p[1]), float(p[2]), self._tris,
                                    *self._bvh, self._obj_tri, len(self.scene.objects))

    def _nearest(self, p: np.ndarray):
        """(signed distance of the burr centre (unsigned to a mesh), outward normal, kind,
        object or tissue index)."""
        d, nx, ny, nz, obj, kind, _idx = geometry.nearest(
            float(p[0]), float(p[1]), float(p[2]), *self._geo)
        return d, np.array([nx, ny, nz]), kind, obj

    def _shaft_touches(self, p: np.ndarray, rot: np.ndarray) -> bool:
        """Does the shaft on a burr centre ``p`` touch any object? (FCL for the objects, the
        voxel query for the tooth; a shaft wholly inside a mesh has its burr centre inside it,
        which the caller refuses first.)"""
        axis = rot[:, 2]
        self._shaft.setRotation(rot)
        self._shaft.setTranslation(p + self._shaft_mid * axis)
        for _i, _kind, fobj in self._fcl_objects:
            if fcl.collide(self._shaft, fobj, self._req_bool, fcl.CollisionResult()):
                return True
        ts, tool = self.tooth, self.tool
        if ts is not None:
            return vkern.shaft_contact(
                float(p[0]), float(p[1]), float(p[2]), float(axis[0]), float(axis[1]),
                float(axis[2]), tool.shaft_start, tool.shaft_length, tool.shaft_radius,
                ts.labels, ts.radii, ts.brick_count, ts.brick_items, ts.vmeta,
                self._shaft_res) > 0  # fmt: skip
        return False

    def _release(self, reason: str) -> bool:
        self._released = True
        self._count(reason)
        return False

    def _place_proxy(self, p: np.ndarray) -> None:
        st = self._state
        st[kern.S_PROXY : kern.S_PROXY + 3] = p
        st[kern.S_INITIALISED] = 1.0
        self._placed = True
        self._features[:] = -1

    def _acquire(self, x: np.ndarray, rot: np.ndarray) -> bool:
        """Place the proxy for the first pose (start, reset, new scene) or, while released,
        check whether the tool has left every object. True: the proxy is placed (tracking, or
        re-acquired on the surface and engaging); False: released, zero force."""
        r = self.tool.burr_radius
        tol = self.settings.tolerance
        inside = self._inside_mesh(x)
        d, n, kind, _obj = self._nearest(x)
        if inside < 0 and d >= r:  # the burr is free
            if self._shaft_touches(x, rot):
                return False if self._released else self._release(SHAFT_INSIDE)
            self._place_proxy(x)
            if self._released:
                self._released = False
                self._count(LEFT_OBJECT)
            return True
        if self._released:
            return False  # no force until the tool has left every object
        if inside >= 0:
            return self._release(CENTRE_INSIDE)
        if kind not in _WALL_KINDS:
            # a mesh's or the voxels' distance inside is unsigned or per voxel ball: the depth
            # is only known while the burr centre is outside, and deep in a molar the nearest
            # facet is often not the side the tool came in by
            if d <= 0.0:
                return self._release(CENTRE_INSIDE)
            if r - d > self.settings.reacquire_max_depth:
                return self._release(DEEPER_THAN_REACQUIRE_DEPTH)
        # the free burr centre nearest the TCP: on the surface's offset along its outward normal
        p = x + (r - d) * n
        for _ in range(4):  # a second surface near the first (a fossa, the jaw) pushes it on
            d, n, _kind, _obj = self._nearest(p)
            if d >= r - tol:
                break
            p = p + (r - d + 0.5 * tol) * n
        if d < r - 10.0 * tol or self._inside_mesh(p) >= 0:
            return self._release(NO_FREE_SURFACE_POINT)
        if self._shaft_touches(p, rot):
            return self._release(SHAFT_INSIDE)
        self._place_proxy(p)
        st = self._state
        st[kern.S_ENGAGE_CAP : kern.S_ENGAGE_CAP + 2] = 0.0
        st[kern.S_ENGAGING] = 1.0  # the force ramps in from zero (and the passivity observer
        # is credited with the found spring's energy, _render_kernels.finish_cycle)
        self._count(REACQUIRED)
        return True

    def _released_cycle(self, x: np.ndarray, v: np.ndarray, dt: float) -> np.ndarray:
        """Zero rendered wrench (what is left of a handed-over output still fades)."""
        st = self._state
        st[kern.S_N_CONTACTS] = 0.0
        st[kern.S_PENETRATION] = 0.0
        st[kern.S_BURR] = 0.0
        self.wrench[:] = 0.0
        kern.finish_cycle(x, v, dt, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0, 0.0, st, self.wrench,
                          self.contact_normals, self._params)  # fmt: skip
        return self.wrench
