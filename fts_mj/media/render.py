"""Off-screen frames of a logged run: the arms, the leader's ghost pose, the network, a HUD.

A frame is a replay, never a simulation step: the logged joint angles are written into an
``MjData`` of a render-only copy of the scene (same bodies and joints, plus a sky and a camera
framed for the picture's aspect ratio), ``mj_forward`` places the geoms, and MuJoCo's
``Renderer`` draws them. The leader's pose ``x0(t)`` is a second ``MjData`` whose link geoms
are added to the scene as translucent ghosts, so the ghost is where MuJoCo's own kinematics
puts an arm at ``x0``; the communication graph is drawn as connector geoms between the arm
bases (and from a leader marker to the pinned arms), each link in its own state: gold while it
delivers, grey and thin while nothing is in use, and (with links.delay or links.stale = "hold")
blue, fading with age and labelled with the age of its data, while it uses held data.
"""
from __future__ import annotations

import math
import os
import dataclasses
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from fts_mj.errors import FtsMjError
from fts_mj.media.overlay import atlas, draw_label, text_size

# colours (RGBA 0..1 for geoms, RGB 0..255 for the HUD); why each: the picture must read
# without a legend, so "on" is saturated and thick, "off" is grey and thin
EDGE_ON = (1.0, 0.72, 0.0, 1.0)
EDGE_OFF = (0.55, 0.55, 0.58, 0.9)
EDGE_WIDTH_ON = 0.03  # [m] connector radius while the link delivers
EDGE_WIDTH_OFF = 0.008  # [m] while it does not
# a link that got nothing new but uses held (or delayed) data: blue, fading as the data ages
EDGE_HELD = (0.15, 0.45, 0.95)
EDGE_WIDTH_HELD = 0.018  # [m]
HELD_FADE_S = 1.0  # [s] age at which a held link has faded to its faintest
HELD_ALPHA_MIN = 0.3
AGE_TEXT = (20, 60, 150)
EDGE_DEPTH = 0.25  # [m] edges and the leader marker sit behind the arms (+y, away from the camera)
LEADER_RGBA = (0.12, 0.12, 0.14, 1.0)
LEADER_RADIUS = 0.12  # [m]
GHOST_RGBA = (0.15, 0.15, 0.2, 0.3)
GHOST_SCALE = 1.9  # ghost capsules are fatter than the links, so a synchronized arm shows a halo
GHOST_DEPTH = 0.1  # [m] ghosts sit just behind the arms (+y), so an arm on its ghost keeps its colour
STATUS_ON = (25, 140, 60)
STATUS_OFF = (120, 120, 120)
HUD_TEXT = (255, 255, 255)
SKY = ((0.97, 0.98, 1.0), (0.78, 0.82, 0.9))  # gradient, top to horizon
MARGIN = 0.25  # [m] free space around what the camera frames
# arms standing in a row on the floor (model.layout = "row") are filmed from the front-left and
# above, so that a long row fills the frame's height, not only its width; the links between them
# are drawn as arcs rising from the floor behind the row, each as high as its span makes it, so
# that the links of a row (a ring's 4-1 along 1-2, 2-3, 3-4) never lie on top of one another
ROW_AZIMUTH = 62.0  # [deg] the camera's view direction from the row's normal (+y) toward +x
ROW_ELEVATION = 10.0  # [deg] the camera looks down by this angle
ROW_FOVY = 18.0  # [deg] a long lens from afar: the far arms are drawn nearly as large as the near ones
ROW_LATERAL = 0.4  # the arms' sideways extent framed, in units of their reach (they stand upright)
ROW_ARC = 0.15  # an arc's height per metre of the link's span
ROW_ARC_SEGMENTS = 12
# the first legend that fits the frame's width is drawn
LEGENDS = ("ghost: leader's pose x0(t) on every arm   gold link: delivering   grey link: rest",
           "ghost: leader's pose x0(t)   gold: delivering   grey: rest",
           "ghost = x0(t)  gold = on  grey = rest")
# with links.delay or links.stale = "hold" (the trajectory logs the data's age)
HELD_LEGENDS = ("ghost: leader's pose x0(t)   gold: delivering   blue: held (age of the data)   grey: nothing",
                "ghost = x0(t)  gold = delivering  blue = held (age)  grey = nothing",
                "gold = on  blue = held  grey = off")
MSAA_CHOICES = (0, 1, 2, 4, 8)  # multisamples per pixel the off-screen buffer may take
# A round geom (sphere, capsule, cylinder) is drawn as a polygon of numslices sides: its outline
# falls inside the true circle by r (1 - cos(pi / numslices)) at most. MuJoCo's 28 slices are for
# any size; the renderer takes the fewest that keep that gap under this many pixels for the
# largest round thing in its frame (on llvmpipe each triangle costs, however small)
MAX_SAGITTA_PX = 0.25  # [px]
MIN_SLICES = 8
SATURATED_RGBA = (0.9, 0.05, 0.05, 1.0)  # the marker on a joint whose torque was clipped
SATURATED_RADIUS = 0.09  # [m per m of the arms' reach]


# the background (sky, haze, a floor below every arm's reach) is drawn once and baked into a
# texture on a plane facing the camera at this fraction of the far clip distance (MuJoCo's
# skybox sits at 0.7 of it); floor planes the backdrop stands in for move to BAKED_GROUP
BACKDROP_DEPTH = 0.5
BAKED_GROUP = 5
MOVING_MARGIN_PX = 3  # [px] around the part of the frame anything moving can reach


class RenderError(FtsMjError):
    """Off-screen rendering is not available (no working OpenGL backend) or was misused."""


@dataclass(frozen=True)
class FrameState:
    """Everything one frame shows, taken from one logged row of a trajectory."""

    t: float  # [s] simulated time of the row
    x: np.ndarray  # (N, dof) joint angles [rad]
    x0: np.ndarray  # (dof,) leader pose [rad]
    links: np.ndarray  # (E,) bool: the gate delivers on link e at t (order of SceneRenderer.links)
    schedule_up: bool  # the run's global schedule communicates at t (false: the REST badge)
    error: float  # max over arms and joints of |x_i - x0| [rad]
    saturated: np.ndarray | None = None  # (N, dof) bool: the motor clipped the law's torque (actuator.torque_limit)
    # (E,) [s]: age of the data link e uses (older of its directions), NaN when none is in use;
    # None when the run logs no ages (no links.delay, no links.stale = "hold")
    ages: np.ndarray | None = None


def link_state(on: bool, age: float) -> str:
    """How a drawn link looks: "delivering" (a new message arrived), "held" (no new one, older
    data in use, age [s] finite), or "dropped" (nothing in use: rest, loss, nothing arrived)."""
    if on:
        return "delivering"
    return "held" if age is not None and math.isfinite(age) else "dropped"


def held_rgba(age: float) -> tuple[float, float, float, float]:
    """Colour of a held link whose data is ``age`` [s] old: blue, fading linearly to
    HELD_ALPHA_MIN at HELD_FADE_S."""
    a = 1.0 - (1.0 - HELD_ALPHA_MIN) * min(max(age, 0.0) / HELD_FADE_S, 1.0)
    return (*EDGE_HELD, a)


def age_text(age: float) -> str:
    """A data age [s] as a short label: "40 ms", "1.2 s"."""
    return f"{age * 1e3:.0f} ms" if age < 1.0 else f"{age:.1f} s"

# the largest frame side [px]: 8K video is 7680 x 4320; H.264's level 6.2 stops at 8192, and
# each frame is width x height x 3 bytes in every buffer (100000 x 100000 was 30 GB apiece)
MAX_SIDE = 8192


def check_size(width: int, height: int) -> None:
    """Raise RenderError unless width, height [px] are even integers from 32 to MAX_SIDE."""
    if not (isinstance(width, int) and isinstance(height, int)) or width < 32 or height < 32 \
            or width % 2 or height % 2:
        raise RenderError(f"frame size {width}x{height} is not allowed: width and height must be even "
                          "numbers of pixels, at least 32 (H.264 with 4:2:0 chroma needs even sizes)")
    if width > MAX_SIDE or height > MAX_SIDE:
        raise RenderError(f"frame size {width}x{height} is not allowed: width and height are at most {MAX_SIDE} "
                          "pixels (8K video is 7680x4320)")


def open_renderer(model, width: int, height: int):
    """``mujoco.Renderer`` or a one-line :class:`RenderError` saying what to install."""
    import mujoco

    from fts_mj.media import glbackend

    backend = _backend_in_use()
    wanted = os.environ.get("MUJOCO_GL", "").lower().strip()
    if backend != wanted:
        raise RenderError(f"mujoco was imported with MUJOCO_GL={backend!r} before fts_mj set MUJOCO_GL={wanted!r}: "
                          "import fts_mj before mujoco or dm_control, or set MUJOCO_GL=egl in the environment")
    if backend in glbackend.DISABLED:
        raise RenderError(f"off-screen rendering is unavailable ({glbackend.problem or 'MUJOCO_GL=' + backend}); "
                          f"{glbackend.hint or glbackend.INSTALL_HINT}")
    try:
        return mujoco.Renderer(model, height=height, width=width)
    except Exception as exc:  # ImportError, RuntimeError, OpenGL errors: all mean "no GL here"
        reason = " ".join(str(exc).split()) or type(exc).__name__
        raise RenderError(f"off-screen rendering failed with MUJOCO_GL={backend!r} ({reason[:200]}); "
                          f"{glbackend.INSTALL_HINT}, and leave MUJOCO_GL unset (or egl / osmesa)") from None


def graph_links(traj) -> list[tuple[int, int]]:
    """Undirected links to draw, (a, b) with 0 the leader, read from the graph G the run
    logged (``traj.links``): the pins, then the follower edges (a < b), each pair once."""
    pairs = {(min(int(s), int(r)), max(int(s), int(r))) for s, r in np.asarray(traj.links)}
    return sorted(p for p in pairs if p[0] == 0) + sorted(p for p in pairs if p[0] > 0)


def _backend_in_use() -> str:
    """The backend mujoco chose when it was imported (it reads MUJOCO_GL only then)."""
    try:
        from mujoco.rendering.classic import gl_context
    except ImportError:  # older layout
        from mujoco import gl_context
    return getattr(gl_context, "_MUJOCO_GL", os.environ.get("MUJOCO_GL", "").lower().strip())


BACKDROP = "fts_backdrop"  # the texture and material of the baked background (SceneRenderer)


def render_model(scenario, width: int, height: int, samples: int | None = None, backdrop: bool = False):
    """The render-only model: the scenario's scene plus a sky, framebuffer >= the frame, and
    ``samples`` multisamples per pixel (anti-aliasing; None keeps the scene's, MuJoCo's 4).
    ``backdrop``: also a ``width`` x ``height`` texture and an unlit material, both named
    :data:`BACKDROP`, into which :class:`SceneRenderer` bakes the static background."""
    import mujoco

    from fts_mj.model.scene import compose

    root = compose(scenario)
    root.asset.add("texture", name="fts_sky", type="skybox", builtin="gradient", rgb1=SKY[0], rgb2=SKY[1],
                   width=64, height=64)
    if backdrop:
        root.asset.add("texture", name=BACKDROP, type="2d", builtin="flat", rgb1=(0, 0, 0), width=width,
                       height=height)
        # white and fully emissive: fixed-function lighting clamps the lit colour to 1, so the
        # texture's colour is drawn as it is, whatever the lights (texrepeat: set per camera)
        root.asset.add("material", name=BACKDROP, texture=BACKDROP, rgba=(1, 1, 1, 1), emission=1.0,
                       specular=0.0, shininess=0.0, reflectance=0.0, texuniform=True)
    glob = root.visual.get_children("global")
    glob.offwidth = max(glob.offwidth or 640, width)
    glob.offheight = max(glob.offheight or 480, height)
    if samples is not None:
        if samples not in MSAA_CHOICES:
            raise RenderError(f"anti-aliasing samples = {samples!r} is not allowed; choose one of {MSAA_CHOICES}")
        root.visual.get_children("quality").offsamples = samples
    return mujoco.MjModel.from_xml_string(root.to_xml_string(), assets=root.get_assets())


def quad_planes(m) -> list[int]:
    """Make every infinite plane of the render-only model ``m`` a finite one of 2 x 2 quads that
    draws the same pixels; return the ids of the planes changed.

    MuJoCo draws an infinite plane as a grid of 200 x 200 quads about 800 m across: 80 000
    triangles a frame, most of them off screen or thinner than a pixel near the horizon, a third
    of a frame's time on llvmpipe. The lighting is per vertex, but the scene's lights are
    directional and the floor's specular reflection points away from the camera, so its colour
    does not vary over the grid: four quads as large as the grid, with the same texture
    coordinates per metre, give the same floor (tests/test_render_tuned.py compares frames).
    The texture: an infinite plane maps x [m] to ``texrepeat * x / 2 - 1/2`` (MuJoCo's
    render_gl3.c); a finite one of half-size L with ``texuniform`` to ``texrepeat * (x + L) / 2``:
    the same, modulo whole repeats, when ``texrepeat * L`` is an odd integer. A plane whose
    material other geoms share, or whose texture is not 2D, is left as it is."""
    import mujoco

    zfar = m.vis.map.zfar * m.stat.extent
    rgb_role = int(mujoco.mjtTextureRole.mjTEXROLE_RGB)
    changed = []
    for g in np.nonzero(m.geom_type == int(mujoco.mjtGeom.mjGEOM_PLANE))[0]:
        if m.geom_size[g, 0] > 0 or m.geom_size[g, 1] > 0:
            continue  # finite already (a plane finite along one axis only is left as MuJoCo draws it)
        mat = int(m.geom_matid[g])
        rep = np.zeros(2)
        if mat >= 0:
            tex = int(m.mat_texid[mat, rgb_role])
            if tex >= 0 and (int(m.tex_type[tex]) != int(mujoco.mjtTexture.mjTEXTURE_2D)
                             or (m.mat_texrepeat[mat] <= 0).any()):
                continue
            if (m.geom_matid == mat).sum() > 1:
                continue  # texuniform would change the other geoms' textures
            rep = m.mat_texrepeat[mat] if tex >= 0 else rep
        half = np.zeros(2)
        for k in range(2):  # MuJoCo's grid of an infinite axis (render_context.c, makePlane)
            step = 2.0 / rep[k] if rep[k] > 0 else 2.1 * zfar / (mujoco.mjMAXPLANEGRID - 2)
            edge = (2.1 * zfar + 2 * step) / mujoco.mjMAXPLANEGRID * (mujoco.mjMAXPLANEGRID / 2)
            # the smallest L >= the grid's edge with texrepeat * L odd (any L without a texture)
            half[k] = (2 * math.ceil((edge * rep[k] + 1) / 2) - 1) / rep[k] if rep[k] > 0 else edge
        m.geom_size[g] = (half[0], half[1], half.max())  # grid spacing >= the size: 2 x 2 quads
        if mat >= 0:
            m.mat_texuniform[mat] = True
        changed.append(int(g))
    return changed


_GL: dict = {}


def _gl_function(name: str, *argtypes):
    """The OpenGL function ``name`` of the off-screen backend in use, as a ctypes function of
    ``argtypes`` returning nothing (ctypes lets Python's lock go during the call), or None.
    Looked up through the backend's own GetProcAddress, not PyOpenGL: importing OpenGL.GL
    takes seconds, longer than a short clip."""
    import ctypes
    import ctypes.util

    backend = _backend_in_use()
    if (backend, name) in _GL:
        return _GL[backend, name]
    fn = None
    lookup = {"egl": ("EGL", "eglGetProcAddress"), "osmesa": ("OSMesa", "OSMesaGetProcAddress")}.get(backend)
    try:
        if lookup is not None:
            lib = ctypes.CDLL(ctypes.util.find_library(lookup[0]) or f"lib{lookup[0]}.so.1")
            get = getattr(lib, lookup[1])
            get.restype, get.argtypes = ctypes.c_void_p, [ctypes.c_char_p]
            address = get(name.encode())
            fn = ctypes.CFUNCTYPE(None, *argtypes)(address) if address else None
    except (OSError, AttributeError):
        fn = None
    _GL[backend, name] = fn
    return fn


def _gl_finish():
    """``glFinish`` (see :func:`_gl_function`), or None."""
    return _gl_function("glFinish")


GL_TEXTURE_2D, GL_TEXTURE_MIN_FILTER, GL_TEXTURE_MAG_FILTER, GL_NEAREST = 0x0DE1, 0x2801, 0x2800, 0x2600


def _nearest(texture: int) -> bool:
    """Sample the OpenGL 2D texture ``texture`` at its nearest texel, without mipmaps (MuJoCo
    makes every texture trilinear); False where the functions are missing."""
    import ctypes

    bind = _gl_function("glBindTexture", ctypes.c_uint, ctypes.c_uint)
    param = _gl_function("glTexParameteri", ctypes.c_uint, ctypes.c_uint, ctypes.c_int)
    if bind is None or param is None:
        return False
    bind(GL_TEXTURE_2D, texture)
    param(GL_TEXTURE_2D, GL_TEXTURE_MIN_FILTER, GL_NEAREST)
    param(GL_TEXTURE_2D, GL_TEXTURE_MAG_FILTER, GL_NEAREST)
    bind(GL_TEXTURE_2D, 0)
    return True


def slices_for(radius_px: float, most: int) -> int:
    """Sides of the polygon a round geom of ``radius_px`` [px] is drawn with: the fewest (at least
    MIN_SLICES, at most ``most``) whose outline stays within MAX_SAGITTA_PX of the circle."""
    if radius_px <= MAX_SAGITTA_PX:
        return min(MIN_SLICES, most)
    n = math.ceil(math.pi / math.acos(1.0 - MAX_SAGITTA_PX / radius_px))
    return int(min(max(n, MIN_SLICES), most))


def _pose_key(state: FrameState) -> tuple:
    """What of a state decides where its geoms are: the arms', the leader's and the saturation
    markers' poses (the links lie where they lie; their state only changes their colour and
    a width at most the delivering one's, which :meth:`SceneRenderer.fitted_rect` bounds)."""
    sat = None if state.saturated is None else np.asarray(state.saturated, bool).tobytes()
    return np.asarray(state.x, float).tobytes(), np.asarray(state.x0, float).tobytes(), sat


class SceneRenderer:
    """Renders :class:`FrameState` s of one scenario at one size; reuse it for every frame.

    ``reference=True`` draws the scene as MuJoCo does by default (28-sided round geoms, the
    floor's grid of 200 x 200 quads, the skybox and the whole frame every time): the frames
    before the renderer was tuned, which the tests and ``fts-mj bench`` compare the tuned ones
    with. Otherwise the floor is 4 quads (:func:`quad_planes`), round geoms get the sides their
    size in pixels needs (:func:`slices_for`), the background is drawn once and stood in for by
    a textured backdrop (:meth:`_place_backdrop`), and only the part of the frame that anything
    moving can reach is drawn (:meth:`moving_rect`); the pixels are the same to within the
    tests' tolerance."""

    def __init__(self, scenario, *, links: list[tuple[int, int]], width: int = 640, height: int = 480,
                 samples: int | None = None, camera: str = "front", reference: bool = False,
                 fit: Sequence[FrameState] | None = None):
        import mujoco

        check_size(width, height)
        self.scenario = scenario
        self.width, self.height = width, height
        self.model = m = render_model(scenario, width, height, samples, backdrop=not reference)
        n = scenario.network.n_agents
        self.n_agents = n
        from fts_mj.model.scene import arm_files, arm_layout, arm_reach

        self.layout = arm_layout(m, n)  # the controlled joints, read from the model
        self.qpos_adr = self.layout.qpos_adr  # (N, dof)
        self.dof = self.layout.dof
        self.cam_id = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_CAMERA, camera)
        if self.cam_id < 0:
            raise RenderError(f"the scene has no camera named {camera!r}")
        self.data = mujoco.MjData(m)
        self.ghost = mujoco.MjData(m)
        mujoco.mj_forward(m, self.data)
        self.bases = self.data.xpos[self.layout.root_body].copy()  # (N, 3) [m]: each arm's attachment frame
        # how far the arms reach, from their models (the paper's arm: base to tip at q = 0, 1 m):
        # the frame is the scene's extent, not a fixed size
        self.reach = max(arm_reach(f) for f in dict.fromkeys(arm_files(scenario)))
        self.links = list(links)  # (a, b) node pairs to draw, as graph_links(trajectory) gives them
        self.leader_pos = self._leader_position()
        size = max(10, round(height / 30))
        self.glyphs = atlas(size)
        self.glyphs_bold = atlas(size, bold=True)
        self.small = atlas(max(9, round(size * 0.8)))
        self.hud_margin = max(6, height // 60)  # [px] from the frame's edges
        self.hud_pad = max(3, height // 160)  # [px] inside a label box and between boxes
        self._frame_camera()
        mujoco.mj_forward(m, self.data)
        # the camera is fixed: its pose, read once, serves project() from any thread
        self.cam_pos = self.data.cam_xpos[self.cam_id].copy()
        self.cam_mat = self.data.cam_xmat[self.cam_id].reshape(3, 3).copy()
        self.reference = reference
        self.option = mujoco.MjvOption()
        self.ghost_option = mujoco.MjvOption()
        self.ghost_option.geomgroup[:] = 1
        self.pert = mujoco.MjvPerturb()
        self.camera = mujoco.MjvCamera()
        self.camera.type, self.camera.fixedcamid = mujoco.mjtCamera.mjCAMERA_FIXED, self.cam_id
        self.last_boxes: dict[str, tuple[int, int, int, int]] = {}
        # called with a stage's name as each stage of a frame ends (fts_mj.media.profile); None: no marks
        self.mark = None
        # frames drawn whole because something in them reached outside the moving rectangle
        self.outside_frames = 0
        # the planes made finite, with the pose an infinite one needs in the scene for the haze
        self.haze_planes: list[int] = []
        if not reference:  # before the GL context: MuJoCo builds its meshes from the model then
            self.haze_planes = quad_planes(m)
            q = m.vis.quality
            q.numslices = slices_for(self.round_radius_px(), int(q.numslices))
            # a sphere's stacks span 180 degrees, its slices 360: half as many for the same gap;
            # even, because each half sphere of a capsule takes half of them
            q.numstacks = int(min(max(4, 2 * math.ceil(q.numslices / 4)), q.numstacks))
            self._place_backdrop(fit)
            # the off-screen buffer holds the moving rectangle only: llvmpipe clears, multisamples,
            # resolves and reads every pixel of it each frame (the view is the whole frame's)
            left, top, right, bottom = self.backdrop_rect
            m.vis.global_.offwidth, m.vis.global_.offheight = right - left, bottom - top
            self.renderer = open_renderer(m, right - left, bottom - top)
        else:
            self.renderer = open_renderer(m, width, height)
        self.scene = self.renderer.scene  # where the frame's geoms go (see fitted_rect)
        if not reference:
            self._bake_backdrop()

    # ---- the baked background -----------------------------------------------------------------
    def _place_backdrop(self, fit=None) -> None:
        """Where the backdrop goes (before the GL context: the texture's scale is a material's).

        Nothing in the background moves, and the camera is fixed: the sky, the haze and a floor
        below every arm's reach are drawn once (:meth:`_bake_backdrop`) into the image
        ``self.backdrop``. Each frame draws, in place of them, one textured rectangle facing the
        camera at BACKDROP_DEPTH of the far clip distance, as large as the part of the view that
        anything moving can reach (:meth:`moving_rect`); its texels fall on the frame's pixels
        one to one (a plane square to the view has no perspective across it), so OpenGL blends
        the translucent ghost and anti-aliases every edge against the very pixels it would have
        drawn. Outside that rectangle nothing is drawn or read: the frame is the stored image."""
        m = self.model
        zfar = float(m.vis.map.zfar * m.stat.extent)
        self.backdrop_depth = BACKDROP_DEPTH * zfar  # [m] behind everything that moves, inside the far clip
        self.metres_per_px = 2 * self.backdrop_depth * math.tan(math.radians(m.cam_fovy[self.cam_id]) / 2) / self.height
        self.backdrop_mat = int(m.mat(BACKDROP).id)
        self.backdrop_tex = int(m.tex(BACKDROP).id)
        # a finite plane with texuniform maps x [m] from its edge to texrepeat * x / 2 repeats:
        # one texel per pixel of the frame, the rectangle's corner on the texture's first texel
        m.mat_texrepeat[self.backdrop_mat] = 2.0 / (np.array([self.width, self.height]) * self.metres_per_px)
        self.hidden_planes = [g for g in self.haze_planes if self._clear_of(g)]
        for g in self.hidden_planes:
            m.geom_group[g] = BAKED_GROUP
        self.backdrop_rect = self.moving_rect()
        self.fitted, self.fitted_poses = False, set()
        if fit is not None and self._backdrop_unlit():
            rect = self.fitted_rect(fit)
            if rect is not None:
                self.backdrop_rect, self.fitted = rect, True

    def _fattest(self) -> float:
        """[m] the largest radius of anything drawn around an arm: its round geoms (the ghost's
        GHOST_SCALE times fatter), the links, the saturation markers."""
        import mujoco

        m = self.model
        round_types = [int(getattr(mujoco.mjtGeom, f"mjGEOM_{t}")) for t in ("SPHERE", "CAPSULE", "CYLINDER", "ELLIPSOID")]
        sizes = m.geom_size[np.isin(m.geom_type, round_types)]
        return max([float(sizes[:, :1].max() * GHOST_SCALE) if len(sizes) else 0.0, EDGE_WIDTH_ON,
                    SATURATED_RADIUS * self.reach])

    def moving_rect(self) -> tuple[int, int, int, int]:
        """(left, top, right, bottom) [px, rows from the top, right and bottom exclusive]: the
        part of the frame that anything a frame draws over the background can reach: each arm
        (and its ghost, GHOST_DEPTH behind it) within its reach of its base, the links, the
        leader marker, each with its fattest radius, and a margin of MOVING_MARGIN_PX for the
        anti-aliasing. The whole frame when any of it could be behind the camera."""
        r = self.reach + self._fattest()
        corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], dtype=float)
        pts = [b + d + r * corners for b in self.bases for d in (np.zeros(3), np.array([0.0, GHOST_DEPTH, 0.0]))]
        pts.append(self.leader_pos + LEADER_RADIUS * corners)
        for a, b in self.links:
            pts += [p + EDGE_WIDTH_ON * corners for p in self.link_path(a, b)]
        pts = np.concatenate(pts)
        depth = (pts - self.cam_pos) @ -self.cam_mat[:, 2]
        if (depth <= 0.01).any():
            return 0, 0, self.width, self.height
        uv = self.project(pts)
        lo = np.clip(np.floor(uv.min(axis=0)).astype(int) - MOVING_MARGIN_PX, 0, [self.width - 1, self.height - 1])
        hi = np.clip(np.ceil(uv.max(axis=0)).astype(int) + MOVING_MARGIN_PX, lo + 1, [self.width, self.height])
        return int(lo[0]), int(lo[1]), int(hi[0]), int(hi[1])

    def _backdrop_unlit(self) -> bool:
        """Whether nothing of the background can show a moving thing's shadow or reflection:
        every geom of the world body but the arms' mounts (group 1) is a plane the backdrop
        stands in for (:data:`BAKED_GROUP`, not drawn). Only then may the moving rectangle be
        fitted to the arms' poses (:meth:`fitted_rect`); a floor the arms stand on is drawn."""
        m = self.model
        static = np.nonzero((m.geom_bodyid == 0) & (m.geom_group != 1))[0]
        return all(int(m.geom_group[g]) == BAKED_GROUP for g in static)

    def fitted_rect(self, states: Sequence[FrameState]) -> tuple[int, int, int, int] | None:
        """(left, top, right, bottom) [px]: the part of the frame the moving geoms of
        ``states`` reach (:meth:`moving_box` of each frame's scene, built without drawing it),
        or None when some frame cannot be bounded. For a clip known in advance: the arms of the
        paper's run stay within a third of their reach (measured: 55 % of the pixels of
        :meth:`moving_rect`), and llvmpipe's work per frame goes with the pixels drawn."""
        import mujoco

        states = list(states)
        if not states:
            return None
        self.scene, boxes = mujoco.MjvScene(self.model, maxgeom=10000), []
        # where the links lie does not depend on the state; how thick they are does: they are
        # bounded once, every link delivering (the thickest), and each frame's arms and ghost
        widest = dataclasses.replace(states[0], links=np.ones(len(self.links), bool), ages=None)
        try:
            for k, state in enumerate([widest, *states]):
                self._build_scene(state, baked=True, network=k == 0)
                boxes.append(self.moving_box())
                if boxes[-1] is None:
                    return None
        finally:
            del self.scene
        self.fitted_poses = {_pose_key(s) for s in states}  # frames of these poses need no check
        b = np.array(boxes)
        return int(b[:, 0].min()), int(b[:, 1].min()), int(b[:, 2].max()), int(b[:, 3].max())

    def moving_box(self) -> tuple[int, int, int, int] | None:
        """(left, top, right, bottom) [px, right and bottom exclusive] around every geom now in
        the scene but the background's (static geoms outside group 1, which the backdrop holds):
        each geom's bounding sphere (its type's, a mesh's ``geom_rbound``; a capsule's or a
        cylinder's, two spheres of its radius at its ends) projected through the corners of its cube, widened by MOVING_MARGIN_PX for the anti-aliasing. None when a geom
        cannot be bounded (a plane, a line...) or lies behind the camera."""
        import mujoco

        m, scn = self.model, self.scene
        T = mujoco.mjtGeom
        sphere, capsule, cylinder, ellipsoid, box, mesh = (int(t) for t in (
            T.mjGEOM_SPHERE, T.mjGEOM_CAPSULE, T.mjGEOM_CYLINDER, T.mjGEOM_ELLIPSOID, T.mjGEOM_BOX, T.mjGEOM_MESH))
        geom_obj = int(mujoco.mjtObj.mjOBJ_GEOM)
        bodies, groups = m.geom_bodyid, m.geom_group
        centres, radii = [], []
        for g in scn.geoms[:scn.ngeom]:  # plain floats: numpy's scalars cost more than the geoms
            gtype, objid = g.type, g.objid
            own = g.objtype == geom_obj and objid >= 0
            if own and bodies[objid] == 0 and groups[objid] != 1:
                continue  # the background's: baked into the backdrop
            size, pos = g.size.tolist(), g.pos.tolist()
            if gtype == capsule or gtype == cylinder:  # two spheres of its radius at its ends hold it
                mat = g.mat.tolist()
                h = size[2]
                for sign in (h, -h):
                    centres.append([pos[0] + sign * mat[0][2], pos[1] + sign * mat[1][2], pos[2] + sign * mat[2][2]])
                    radii.append(size[0])
                continue
            if gtype == sphere:
                r = size[0]
            elif gtype == ellipsoid:
                r = max(size)
            elif gtype == box:
                r = math.sqrt(size[0] ** 2 + size[1] ** 2 + size[2] ** 2)
            elif gtype == mesh and own:
                r = float(m.geom_rbound[objid])
            else:
                return None
            centres.append(pos)
            radii.append(r)
        if not centres:
            return 0, 0, 1, 1
        corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], dtype=float)
        pts = (np.array(centres)[:, None, :] + np.array(radii)[:, None, None] * corners).reshape(-1, 3)
        if ((pts - self.cam_pos) @ -self.cam_mat[:, 2] <= 0.01).any():
            return None
        uv = self.project(pts)
        lo = np.clip(np.floor(uv.min(axis=0)).astype(int) - MOVING_MARGIN_PX, 0, [self.width - 1, self.height - 1])
        hi = np.clip(np.ceil(uv.max(axis=0)).astype(int) + MOVING_MARGIN_PX, lo + 1, [self.width, self.height])
        return int(lo[0]), int(lo[1]), int(hi[0]), int(hi[1])

    def _clear_of(self, g: int) -> bool:
        """Nothing a frame draws but the background can reach below plane ``g``: every arm's
        reach from its base (and the fattest marker around it) and the leader marker lie on the
        plane's visible side, so the plane never hides anything and the backdrop can stand in
        for it. Arms standing on a floor (a row) are not clear of it: the floor is drawn."""
        import mujoco

        d = mujoco.MjData(self.model)
        mujoco.mj_kinematics(self.model, d)
        normal, origin = d.geom_xmat[g].reshape(3, 3)[:, 2], d.geom_xpos[g]
        arms = min(float((b - origin) @ normal) for b in self.bases) - self.reach - self._fattest()
        return arms > 0 and float((self.leader_pos - origin) @ normal) - LEADER_RADIUS > 0

    def _bake_backdrop(self) -> None:
        """Draw the background once (sky, haze, floor: nothing that moves) into ``self.backdrop``
        and its part inside the moving rectangle into the backdrop's texture."""
        import mujoco

        state = FrameState(0.0, np.zeros((self.n_agents, self.dof)), np.zeros(self.dof), np.zeros(len(self.links), bool),
                           True, 0.0)
        frame = self.render_scene(state, arms=False, ghost=False, network=False, backdrop=False)
        left, top, right, bottom = self.backdrop_rect
        m = self.model
        tex = m.tex_data[int(m.tex_adr[self.backdrop_tex]):][:self.width * self.height * 3]
        # the texture's first row is the plane's top edge (+y) and its first texel the rectangle's corner
        tex.reshape(self.height, self.width, 3)[:bottom - top, :right - left] = frame[top:bottom, left:right]
        r = self.renderer
        r._gl_context.make_current()
        mujoco.mjr_uploadTexture(m, r._mjr_context, self.backdrop_tex)
        # texels on pixels one to one: the nearest texel is the pixel's, with less work per pixel
        # than MuJoCo's trilinear filter (which gives the same colours at the texels' centres)
        _nearest(int(r._mjr_context.texture[self.backdrop_tex]))
        self.backdrop = frame

    def _add_backdrop(self) -> None:
        import mujoco

        left, top, right, bottom = self.backdrop_rect
        s = self.metres_per_px
        right_dir, up, back = self.cam_mat.T
        centre = (self.cam_pos - self.backdrop_depth * back + ((left + right) / 2 - self.width / 2) * s * right_dir
                  + (self.height / 2 - (top + bottom) / 2) * s * up)
        half = np.array([(right - left) / 2 * s, (bottom - top) / 2 * s])
        g = self._add_geom(mujoco.mjtGeom.mjGEOM_PLANE, (1, 1, 1, 1), size=(*half, half.max()), pos=centre)
        g.mat[:] = self.cam_mat  # the plane's normal (its local z) toward the camera, x right, y up
        g.matid = self.backdrop_mat
        g.emission, g.specular, g.shininess, g.reflectance = 1.0, 0.0, 0.0, 0.0

    # ---- layout -------------------------------------------------------------------------
    @property
    def row(self) -> bool:
        """Arms in a row on the floor (filmed obliquely, links drawn as arcs), not a wall grid."""
        return self.scenario.model.layout == "row"

    def _leader_position(self) -> np.ndarray:
        """Left of the grid, level with the top row: clear of every arm's workspace. Left of a
        row on the floor, at a third of the arms' height: above the floor, not in it."""
        lo = self.bases.min(axis=0)
        top = self.bases[:, 2].max()
        if self.row:  # before the first arm, behind the row: it hides no arm from the front-left
            return np.array([lo[0] - 0.5 * self.reach, EDGE_DEPTH + self.reach, top + max(self.reach / 3, 2 * LEADER_RADIUS)])
        return np.array([lo[0] - self.reach - 0.6, EDGE_DEPTH, top])

    def _hud_bands(self) -> tuple[int, int]:
        """Pixel rows the HUD takes at the top (three label boxes) and the legend at the bottom."""
        m, pad = self.hud_margin, self.hud_pad
        top = m + 2 * (self.glyphs.height + 2 * pad) + (self.glyphs_bold.height + 2 * pad) + 3 * pad
        bottom = m + self.small.height + 3 * pad
        return top, bottom

    def _frame_camera(self) -> None:
        """Move the camera (its orientation kept: facing the x-z plane) so that the arms'
        workspaces and the leader marker fill the rows between the HUD and the legend."""
        if self.row:
            return self._frame_row()
        m = self.model
        lo = np.minimum(self.bases.min(axis=0) - self.reach, self.leader_pos - LEADER_RADIUS)
        lo[2] = max(lo[2], 0.0)  # nothing below the floor (z = 0) needs framing: arms standing on it
        lo = lo - MARGIN
        hi = np.maximum(self.bases.max(axis=0) + self.reach, self.leader_pos + LEADER_RADIUS) + MARGIN
        top, bottom = self._hud_bands()
        rows = self.height - top - bottom
        if rows < self.height / 2:  # a tiny frame: let the HUD overlap the scene instead
            top = bottom = 0
            rows = self.height
        f = (self.height / 2) / math.tan(math.radians(m.cam_fovy[self.cam_id]) / 2)  # focal length [px]
        # distance at which the content's height fits the rows and its width the frame
        dist = max(f * (hi[2] - lo[2]) / rows, f * (hi[0] - lo[0]) / self.width)
        # raise the camera so the content's centre lands in the middle of the free rows
        shift = (top + rows / 2 - self.height / 2) * dist / f
        m.cam_pos[self.cam_id] = ((lo[0] + hi[0]) / 2, -dist, (lo[2] + hi[2]) / 2 + shift)

    def _frame_row(self) -> None:
        """Aim the camera at a row of arms from the front-left and above (:data:`ROW_AZIMUTH`,
        :data:`ROW_ELEVATION`) and place it as near as the arms, the leader marker and the links'
        arcs allow, all inside the rows between the HUD and the legend (perspective included)."""
        import mujoco

        m = self.model
        az, el = math.radians(ROW_AZIMUTH), math.radians(ROW_ELEVATION)
        fwd = np.array([math.sin(az) * math.cos(el), math.cos(az) * math.cos(el), -math.sin(el)])
        right = np.cross(fwd, [0.0, 0.0, 1.0])
        right /= np.linalg.norm(right)
        up = np.cross(right, fwd)
        quat = np.zeros(4)
        mujoco.mju_mat2Quat(quat, np.column_stack([right, up, -fwd]).ravel())
        m.cam_quat[self.cam_id] = quat
        m.cam_fovy[self.cam_id] = ROW_FOVY
        side = ROW_LATERAL * self.reach
        pts = [self.leader_pos + d for d in (np.eye(3) * LEADER_RADIUS).tolist() + (-np.eye(3) * LEADER_RADIUS).tolist()]
        for b in self.bases:
            for dx in (-side, side):
                for dy in (-side, side):
                    for z in (b[2], b[2] + self.reach):
                        pts.append(np.array([b[0] + dx, b[1] + dy, z]))
        for a, b in self.links:
            pts += list(self.link_path(a, b))
        pts = np.array(pts)
        centre = (pts.min(axis=0) + pts.max(axis=0)) / 2
        rel = pts - centre
        xr, yu, zf = rel @ right, rel @ up, rel @ fwd
        top, bottom = self._hud_bands()
        rows = self.height - top - bottom
        if rows < self.height / 2:
            top = bottom = 0
            rows = self.height
        f = (self.height / 2) / math.tan(math.radians(m.cam_fovy[self.cam_id]) / 2)
        target = self.height / 2 - (top + rows / 2)  # the free rows' centre, up from the frame's centre [px]

        def place(dist):  # the camera's offsets (right, up) that centre the content, and whether it fits
            a = b = 0.0
            for _ in range(4):
                depth = dist + zf
                if (depth <= 0.05).any():
                    return a, b, False
                u, v = f * (xr - a) / depth, f * (yu - b) / depth
                a += (u.min() + u.max()) / 2 * dist / f
                b += ((v.min() + v.max()) / 2 - target) * dist / f
            depth = dist + zf
            u, v = f * (xr - a) / depth, f * (yu - b) / depth
            return a, b, (u.max() - u.min() <= self.width - 2 * self.hud_margin and v.max() - v.min() <= rows)

        lo_d, hi_d = 0.1, 10.0 * (np.ptp(pts, axis=0).max() + 1.0)
        for _ in range(50):  # bisection: the nearest distance that still fits
            mid = (lo_d + hi_d) / 2
            lo_d, hi_d = (lo_d, mid) if place(mid)[2] else (mid, hi_d)
        a, b, _ = place(hi_d)
        m.cam_pos[self.cam_id] = centre - hi_d * fwd + a * right + b * up

    def round_radius_px(self) -> float:
        """The largest radius [px] a round geom can have in this frame: the model's spheres,
        capsules and cylinders, the leader's ghost (GHOST_SCALE times fatter), the leader marker,
        the links and saturation markers, each at the nearest any arm comes to the camera."""
        import mujoco

        m = self.model
        round_types = [int(getattr(mujoco.mjtGeom, f"mjGEOM_{t}")) for t in ("SPHERE", "CAPSULE", "CYLINDER", "ELLIPSOID")]
        sizes = m.geom_size[np.isin(m.geom_type, round_types)]
        radius = max([float(sizes[:, :1].max() * GHOST_SCALE) if len(sizes) else 0.0, LEADER_RADIUS,
                      EDGE_WIDTH_ON, SATURATED_RADIUS * self.reach])
        fwd = -self.cam_mat[:, 2]
        depth = min(float((p - self.cam_pos) @ fwd) for p in [*self.bases, self.leader_pos]) - self.reach
        f = (self.height / 2) / math.tan(math.radians(m.cam_fovy[self.cam_id]) / 2)
        return f * radius / max(depth, 1e-3)

    def link_path(self, a: int, b: int) -> np.ndarray:
        """(k, 3) points [m] along which the link between nodes a and b is drawn: a straight
        segment, or in a row of arms an arc behind the row, as high as its span makes it."""
        pa, pb = self.node_position(a), self.node_position(b)
        if not self.row or a == 0 or b == 0:
            return np.array([pa, pb])
        s = np.linspace(0.0, 1.0, ROW_ARC_SEGMENTS + 1)[:, None]
        bulge = ROW_ARC * abs(pb[0] - pa[0]) * np.sin(np.pi * s)
        return pa + (pb - pa) * s + bulge * np.array([0.0, 0.0, 1.0])

    def node_position(self, node: int) -> np.ndarray:
        """Where a graph node is drawn: 0 the leader marker, i the base of arm i (behind it)."""
        if node == 0:
            return self.leader_pos
        # on a floor, the links lie on it (their radius above it), not half in it
        return self.bases[node - 1] + np.array([0.0, EDGE_DEPTH, EDGE_WIDTH_ON if self.row else 0.0])

    # ---- camera projection (for labels and for tests) ---------------------------------------
    def project(self, points) -> np.ndarray:
        """(k, 2) pixel coordinates (column, row; row 0 at the top) of world points (k, 3)."""
        p = np.atleast_2d(np.asarray(points, dtype=float))
        pc = (p - self.cam_pos) @ self.cam_mat  # columns: camera x (right), y (up), z (back)
        f = (self.height / 2) / math.tan(math.radians(self.model.cam_fovy[self.cam_id]) / 2)
        depth = -pc[:, 2]
        return np.stack([self.width / 2 + f * pc[:, 0] / depth, self.height / 2 - f * pc[:, 1] / depth], axis=1)

    # ---- drawing ------------------------------------------------------------------------------
    def _add_geom(self, gtype, rgba, *, size=(0, 0, 0), pos=(0, 0, 0), connect=None, width=0.0):
        import mujoco

        scn = self.scene
        if scn.ngeom >= scn.maxgeom:
            raise RenderError(f"the render scene is full ({scn.maxgeom} geoms)")
        g = scn.geoms[scn.ngeom]
        mujoco.mjv_initGeom(g, gtype, np.asarray(size, float), np.asarray(pos, float),
                            np.eye(3).ravel(), np.asarray(rgba, np.float32))
        # mjv_initGeom leaves these as the slot had them (a model geom of an earlier scene, or
        # uninitialised memory): moving_box reads them to tell the background's geoms apart
        g.objtype, g.objid, g.category = int(mujoco.mjtObj.mjOBJ_UNKNOWN), -1, int(mujoco.mjtCatBit.mjCAT_DECOR)
        if connect is not None:
            mujoco.mjv_connector(g, gtype, width, np.asarray(connect[0], float), np.asarray(connect[1], float))
        scn.ngeom += 1
        return g

    def _add_ghost(self, x0: np.ndarray, rgba) -> None:
        import mujoco

        for i in range(self.n_agents):
            self.ghost.qpos[self.qpos_adr[i]] = x0
        mujoco.mj_forward(self.model, self.ghost)
        scn = self.scene
        first = scn.ngeom
        mujoco.mjv_addGeoms(self.model, self.ghost, self.ghost_option, self.pert,
                            mujoco.mjtCatBit.mjCAT_DYNAMIC, scn)
        thin = (int(mujoco.mjtGeom.mjGEOM_CAPSULE), int(mujoco.mjtGeom.mjGEOM_CYLINDER))
        for k in range(first, scn.ngeom):
            g = scn.geoms[k]
            g.rgba[:] = rgba
            if int(g.type) in thin:  # a capsule's radius; the half-length is kept (a mesh keeps its shape)
                g.size[0] *= GHOST_SCALE
            g.pos[1] += GHOST_DEPTH
            g.transparent = rgba[3] < 1
            g.emission = 0.2

    def _add_network(self, links: np.ndarray, ages: np.ndarray | None = None) -> None:
        import mujoco

        cap = mujoco.mjtGeom.mjGEOM_CAPSULE
        for e, ((a, b), on) in enumerate(zip(self.links, links)):
            state = link_state(bool(on), None if ages is None else float(ages[e]))
            rgba, width = {"delivering": (EDGE_ON, EDGE_WIDTH_ON), "dropped": (EDGE_OFF, EDGE_WIDTH_OFF),
                           "held": (held_rgba(float(ages[e])) if state == "held" else None, EDGE_WIDTH_HELD)}[state]
            path = self.link_path(a, b)
            for p, q in zip(path[:-1], path[1:]):
                g = self._add_geom(cap, rgba, connect=(p, q), width=width)
                g.transparent = rgba[3] < 1
        self._add_geom(mujoco.mjtGeom.mjGEOM_SPHERE, LEADER_RGBA, size=(LEADER_RADIUS, 0, 0), pos=self.leader_pos)

    def _add_saturation(self, saturated: np.ndarray) -> None:
        """A red ball on every joint (N, dof) whose motor clipped the law's torque at this row."""
        import mujoco

        for i, j in zip(*np.nonzero(saturated)):
            anchor = self.data.xanchor[self.layout.joint_id[i, j]]
            self._add_geom(mujoco.mjtGeom.mjGEOM_SPHERE, SATURATED_RGBA, size=(SATURATED_RADIUS * self.reach, 0, 0),
                           pos=anchor)

    def _add_haze_planes(self) -> None:
        """MuJoCo draws the haze at the horizon of the first infinite plane in the scene: for each
        plane :func:`quad_planes` made finite, an infinite plane of zero size (degenerate quads,
        no pixels) where it lies, so that the haze is drawn as before."""
        import mujoco

        for g in self.haze_planes:
            if not self.option.geomgroup[self.model.geom_group[g]]:
                continue
            geom = self._add_geom(mujoco.mjtGeom.mjGEOM_PLANE, self.model.geom_rgba[g], size=(0, 0, 1),
                                  pos=self.data.geom_xpos[g])
            geom.mat[:] = self.data.geom_xmat[g].reshape(3, 3)

    def render(self, state: FrameState, *, arms: bool = True, ghost: bool = True, network: bool = True,
               hud: bool = True, ghost_rgba=GHOST_RGBA) -> np.ndarray:
        """(height, width, 3) uint8 RGB frame of ``state``, rows from the top: the 3D scene
        (:meth:`render_scene`), then the HUD (:meth:`draw_hud`). The flags leave layers out (for
        tests). This is the one call that makes a picture of a state, for videos, stills and
        anything else that wants one."""
        frame = self.render_scene(state, arms=arms, ghost=ghost, network=network, ghost_rgba=ghost_rgba)
        if hud:
            self.draw_hud(frame, state, network=network)
        return frame

    def render_scene(self, state: FrameState, *, arms: bool = True, ghost: bool = True, network: bool = True,
                     ghost_rgba=GHOST_RGBA, backdrop: bool = True) -> np.ndarray:
        """(height, width, 3) uint8 frame of ``state`` without the HUD: what OpenGL draws. Only
        the thread that made this renderer may call it (its GL context is current there)."""
        import mujoco

        x = np.asarray(state.x, dtype=float)
        if x.shape != (self.n_agents, self.dof):
            raise RenderError(f"a frame needs joint angles of shape ({self.n_agents}, {self.dof}), got {x.shape}")
        baked = backdrop and not self.reference
        layers = {"arms": arms, "ghost": ghost, "network": network, "ghost_rgba": ghost_rgba}
        self._build_scene(state, baked=baked, **layers)
        if baked and self.fitted and _pose_key(state) not in self.fitted_poses:
            box, (left, top, right, bottom) = self.moving_box(), self.backdrop_rect
            if box is None or box[0] < left or box[1] < top or box[2] > right or box[3] > bottom:
                # something reaches outside the rectangle drawn (a pose the rectangle was not
                # fitted to): this frame is drawn whole, as the background was
                self.outside_frames += 1
                baked = False
                self._build_scene(state, baked=False, **layers)
        if baked:  # last of the opaque geoms: the depth test has already rejected what is in front of it
            self._add_backdrop()
        self.renderer.scene.flags[mujoco.mjtRndFlag.mjRND_SKYBOX] = 0 if baked else 1
        if self.mark:
            self.mark("scene")
        return self._draw(baked)

    def _build_scene(self, state: FrameState, *, baked: bool, arms: bool = True, ghost: bool = True,
                     network: bool = True, ghost_rgba=GHOST_RGBA) -> None:
        """``self.scene``: the geoms of ``state`` (the backdrop not yet added), the background's
        planes left out when ``baked`` (the backdrop stands in for them)."""
        import mujoco

        for i in range(self.n_agents):
            self.data.qpos[self.qpos_adr[i]] = state.x[i]
        mujoco.mj_forward(self.model, self.data)
        self.option.geomgroup[1] = 1 if arms else 0  # group 1: the arms' links and mounts
        self.option.geomgroup[BAKED_GROUP] = 0 if baked else 1
        mujoco.mjv_updateScene(self.model, self.data, self.option, None, self.camera,
                               int(mujoco.mjtCatBit.mjCAT_ALL), self.scene)
        if not baked:
            self._add_haze_planes()
        if ghost:
            self._add_ghost(np.asarray(state.x0, dtype=float), ghost_rgba)
        if network:
            self._add_network(np.asarray(state.links, dtype=bool), state.ages)
        if arms and state.saturated is not None:
            self._add_saturation(np.asarray(state.saturated, dtype=bool))

    def _draw(self, baked: bool = False) -> np.ndarray:
        """``Renderer.render()``, but waiting for the rasteriser without holding the GIL.

        llvmpipe draws after ``mjr_render`` has returned, in threads of its own, and
        ``mjr_readPixels`` waits for it holding Python's lock: for tens of milliseconds a frame
        no other thread (the HUD and the hand-over to ffmpeg of the frame before) could run.
        ``glFinish`` (called through ctypes, which lets the lock go) waits first; the pixels are
        the same. Falls back to ``render()`` where the Renderer's internals differ."""
        import mujoco

        r = self.renderer
        ctx, gl, rect = (getattr(r, name, None) for name in ("_mjr_context", "_gl_context", "_rect"))
        finish = _gl_finish()
        if ctx is None or gl is None or rect is None or finish is None:
            if not self.reference:
                raise RenderError("this mujoco's Renderer lacks the internals the tuned renderer draws through "
                                  "(_mjr_context, _gl_context, _rect) or glFinish is missing: use reference=True")
            return r.render()
        if self.reference:
            return self._draw_part(0, 0, self.width, self.height).copy()
        left, top, right, bottom = self.backdrop_rect
        if not baked:  # the whole frame, through the buffer of the moving rectangle's size, a tile at a time
            frame = np.empty((self.height, self.width, 3), dtype=np.uint8)
            for y in range(0, self.height, bottom - top):
                for x in range(0, self.width, right - left):
                    w, h = min(right - left, self.width - x), min(bottom - top, self.height - y)
                    frame[y:y + h, x:x + w] = self._draw_part(x, y, w, h)
            return frame
        # only the moving rectangle was drawn over the background: the rest is the baked image
        part = self._draw_part(left, top, right - left, bottom - top)
        frame = self.backdrop.copy()
        frame[top:bottom, left:right] = part
        if self.mark:
            self.mark("compose")
        return frame

    def _draw_part(self, left: int, top: int, width: int, height: int) -> np.ndarray:
        """(height, width, 3) pixels of the frame from column ``left``, row ``top`` (rows from the
        top): the whole frame's view drawn into the off-screen buffer shifted so that this part
        lands at its corner (a viewport may reach beyond the buffer)."""
        import mujoco

        r = self.renderer
        ctx = r._mjr_context
        r._gl_context.make_current()
        mujoco.mjr_render(mujoco.MjrRect(-left, -(self.height - top - height), self.width, self.height), r.scene, ctx)
        if self.mark:
            self.mark("submit")
        _gl_finish()()
        if self.mark:
            self.mark("rasterise")
        part = np.empty((height, width, 3), dtype=np.uint8)
        mujoco.mjr_readPixels(part, None, mujoco.MjrRect(0, 0, width, height), ctx)
        if self.mark:
            self.mark("read")
        return part[::-1]  # OpenGL's rows start at the bottom

    def draw_hud(self, frame: np.ndarray, state: FrameState, *, network: bool = True) -> None:
        """Node labels, then (on top of them) time, COMMUNICATING / REST, the max position
        error (top left) and a one-line legend (bottom left), drawn into ``frame`` (height,
        width, 3) uint8. Pure numpy on the renderer's fixed camera: any thread may call it."""
        if network:
            s = self.small
            for node in range(self.n_agents + 1):
                # the leader's label sits above its marker, an arm's below its base (clear of the links)
                label = "leader x0(t)" if node == 0 else f"arm {node}"
                w, h = text_size(label, s)
                if node == 0:
                    u, v = self.project(self.leader_pos + [0, 0, LEADER_RADIUS])[0]
                    v -= h + 6
                else:
                    u, v = self.project(self.bases[node - 1] + [0, 0, -0.12])[0]
                draw_label(frame, label, int(round(u - w / 2)) - 2, int(round(v)), s, opacity=0.45, pad=2)
            if state.ages is not None:  # the age of the data every link uses but did not just receive
                for e, (a, b) in enumerate(self.links):
                    age = float(state.ages[e])
                    if not math.isfinite(age) or (state.links[e] and age == 0.0):
                        continue
                    label = age_text(age)
                    w, h = text_size(label, s)
                    path = self.link_path(a, b)
                    u, v = self.project(path[len(path) // 2] if len(path) > 2 else path.mean(axis=0))[0]
                    draw_label(frame, label, int(round(u - w / 2)) - 2, int(round(v - h / 2)) - 2, s,
                               color=AGE_TEXT if not state.links[e] else (110, 80, 0), background=(255, 255, 255),
                               opacity=0.8, pad=2)
        g, pad = self.glyphs, self.hud_pad
        x = y = self.hud_margin
        boxes = {}
        boxes["time"] = draw_label(frame, f"t = {state.t:6.2f} s", x, y, g, pad=pad)
        y += boxes["time"][3] + pad
        status = "COMMUNICATING" if state.schedule_up else "REST"
        boxes["status"] = draw_label(frame, status, x, y, self.glyphs_bold, color=HUD_TEXT,
                                     background=STATUS_ON if state.schedule_up else STATUS_OFF, opacity=1.0,
                                     pad=pad)
        y += boxes["status"][3] + pad
        boxes["error"] = draw_label(frame, f"max |x_i - x0| = {state.error:.2e} rad", x, y, g, pad=pad)
        legends = LEGENDS if state.ages is None else HELD_LEGENDS
        legends = legends if state.saturated is None else tuple(f"{t}   red: torque clipped" for t in legends)
        fits = [t for t in legends if text_size(t, self.small)[0] + 2 * pad <= self.width - 2 * x]
        legend = fits[0] if fits else ""
        h = self.small.height
        boxes["legend"] = draw_label(frame, legend, x, self.height - h - x - 2 * pad, self.small, pad=pad,
                                     opacity=0.45)
        self.last_boxes = boxes

    def close(self) -> None:
        """Close the MuJoCo renderer (and its GL context)."""
        self.renderer.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
