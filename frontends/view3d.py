"""The moderngl 3D view (`duet view3d`): both dancers in 3D on the stage floor.

Bones are drawn as lines and joints as shaded spheres (instanced), the dancer and the performer
in distinct colours, over a one-meter floor grid with the stage bounds and the target marker.
The camera orbits the stage with the mouse (drag to turn, wheel to zoom). The window is pygame
with an OpenGL context; `--screenshot FILE` renders one frame into an offscreen framebuffer of
a standalone EGL context (Mesa's software renderer where there is no GPU).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

import numpy as np

from frontends import (
    PICTURE_SIZE,
    WINDOW_SIZE,
    bones,
    drawable_stage,
    grid_lines,
    timeline_caption,
    timeline_request,
)
from frontends.window import run_window, save_png, settled
from pyengine.show.control import Pause, Resume

if TYPE_CHECKING:
    from collections.abc import Callable

    import moderngl
    import numpy.typing as npt

    from pyengine.records import Telemetry, TickSnapshot
    from pyengine.show.control import Request

    Source = Callable[[], tuple[TickSnapshot, Telemetry] | None]

DANCER = (0.93, 0.28, 0.60)
PERFORMER = (0.22, 0.74, 0.97)
TARGET = (0.98, 0.80, 0.08)
GRID = (0.32, 0.34, 0.40)
BOUNDS = (0.80, 0.80, 0.85)
BACKGROUND = (0.07, 0.08, 0.10)
Segment = tuple[tuple[float, ...], tuple[float, ...], tuple[float, ...]]
"""A line from, to, and its colour."""

_LINES_VS = """
#version 330
uniform mat4 mvp;
in vec3 in_pos;
in vec3 in_color;
out vec3 color;
void main() { gl_Position = mvp * vec4(in_pos, 1.0); color = in_color; }
"""
_LINES_FS = """
#version 330
in vec3 color;
out vec4 frag;
void main() { frag = vec4(color, 1.0); }
"""
_SPHERE_VS = """
#version 330
uniform mat4 mvp;
uniform float radius;
in vec3 in_vert;
in vec3 in_center;
in vec3 in_color;
out vec3 normal;
out vec3 color;
void main() {
    normal = in_vert;
    color = in_color;
    gl_Position = mvp * vec4(in_center + radius * in_vert, 1.0);
}
"""
_SPHERE_FS = """
#version 330
in vec3 normal;
in vec3 color;
out vec4 frag;
void main() {
    float light = 0.35 + 0.65 * max(dot(normalize(normal), normalize(vec3(0.4, 1.0, 0.3))), 0.0);
    frag = vec4(color * light, 1.0);
}
"""


def perspective(fovy: float, aspect: float, near: float, far: float) -> npt.NDArray[np.float32]:
    f = 1.0 / math.tan(fovy / 2)
    m = np.zeros((4, 4), np.float32)
    m[0, 0], m[1, 1] = f / aspect, f
    m[2, 2], m[2, 3] = (far + near) / (near - far), 2 * far * near / (near - far)
    m[3, 2] = -1.0
    return m


def look_at(
    eye: npt.NDArray[np.float64], at: npt.NDArray[np.float64], up: npt.NDArray[np.float64]
) -> npt.NDArray[np.float32]:
    f = at - eye
    f = f / np.linalg.norm(f)
    s = np.cross(f, up)
    s = s / np.linalg.norm(s)
    u = np.cross(s, f)
    m = np.eye(4, dtype=np.float32)
    m[0, :3], m[1, :3], m[2, :3] = s, u, -f
    m[:3, 3] = -m[:3, :3] @ eye
    return m


class OrbitCamera:
    """Orbits ``center`` at ``distance``; ``yaw`` around +Y, ``pitch`` above the floor."""

    def __init__(self) -> None:
        self.yaw, self.pitch, self.distance = math.radians(35.0), math.radians(32.0), 9.5
        self.center = np.array([0.0, 0.8, 0.0])

    def eye(self) -> npt.NDArray[np.float64]:
        cp = math.cos(self.pitch)
        off = np.array([cp * math.sin(self.yaw), math.sin(self.pitch), cp * math.cos(self.yaw)])
        eye: npt.NDArray[np.float64] = self.center + self.distance * off
        return eye

    def matrix(self, aspect: float) -> npt.NDArray[np.float32]:
        view = look_at(self.eye(), self.center, np.array([0.0, 1.0, 0.0]))
        out: npt.NDArray[np.float32] = perspective(math.radians(45.0), aspect, 0.1, 100.0) @ view
        return out

    def drag(self, dx: float, dy: float) -> None:
        self.yaw -= dx * 0.008
        self.pitch = min(math.radians(89.0), max(math.radians(3.0), self.pitch + dy * 0.008))

    def zoom(self, steps: float) -> None:
        self.distance = min(40.0, max(1.5, self.distance * (0.9**steps)))


def project(
    mvp: npt.NDArray[np.float32], p: tuple[float, float, float], size: tuple[int, int]
) -> tuple[float, float]:
    """Pixel coordinates (x right, y down) of a world point."""
    c = mvp @ np.array([p[0], p[1], p[2], 1.0], np.float32)
    ndc = c[:3] / c[3]
    return ((ndc[0] + 1) / 2 * size[0], (1 - ndc[1]) / 2 * size[1])


def _sphere(subdiv: int = 1) -> npt.NDArray[np.float32]:
    """Triangles of a unit icosphere (flat list of vertices)."""
    t = (1 + 5**0.5) / 2
    v = [(-1, t, 0), (1, t, 0), (-1, -t, 0), (1, -t, 0), (0, -1, t), (0, 1, t),
         (0, -1, -t), (0, 1, -t), (t, 0, -1), (t, 0, 1), (-t, 0, -1), (-t, 0, 1)]  # fmt: skip
    f = [(0, 11, 5), (0, 5, 1), (0, 1, 7), (0, 7, 10), (0, 10, 11), (1, 5, 9), (5, 11, 4),
         (11, 10, 2), (10, 7, 6), (7, 1, 8), (3, 9, 4), (3, 4, 2), (3, 2, 6), (3, 6, 8),
         (3, 8, 9), (4, 9, 5), (2, 4, 11), (6, 2, 10), (8, 6, 7), (9, 8, 1)]  # fmt: skip
    tris = np.array([[v[i] for i in face] for face in f], np.float64)
    for _ in range(subdiv):
        a, b, c = tris[:, 0], tris[:, 1], tris[:, 2]
        ab, bc, ca = (a + b) / 2, (b + c) / 2, (c + a) / 2
        tris = np.concatenate(
            [np.stack(x, axis=1) for x in ((a, ab, ca), (b, bc, ab), (c, ca, bc), (ab, bc, ca))]
        )
    tris /= np.linalg.norm(tris, axis=2, keepdims=True)
    return tris.reshape(-1, 3).astype(np.float32)


def _uniform(prog: moderngl.Program, name: str) -> moderngl.Uniform:
    import moderngl

    u = prog[name]
    assert isinstance(u, moderngl.Uniform), name
    return u


class Scene:
    """The GL resources and the drawing of one frame."""

    def __init__(self, ctx: moderngl.Context) -> None:
        self.ctx = ctx
        self.lines = ctx.program(vertex_shader=_LINES_VS, fragment_shader=_LINES_FS)
        self.spheres = ctx.program(vertex_shader=_SPHERE_VS, fragment_shader=_SPHERE_FS)
        sphere = _sphere()
        self.sphere = ctx.buffer(sphere)
        self.n_sphere = len(sphere)
        self.camera = OrbitCamera()
        self.last_mvp: npt.NDArray[np.float32] | None = None

    def _floor(self, stage: tuple[float, float]) -> list[Segment]:
        w, d = stage
        segs: list[Segment] = []
        if not drawable_stage(stage):
            return []
        for gx in grid_lines(w):
            segs.append(((gx, 0.0, -d / 2), (gx, 0.0, d / 2), GRID))
        for gz in grid_lines(d):
            segs.append(((-w / 2, 0.0, gz), (w / 2, 0.0, gz), GRID))
        c = [(-w / 2, -d / 2), (w / 2, -d / 2), (w / 2, d / 2), (-w / 2, d / 2)]
        for i in range(4):
            (x0, z0), (x1, z1) = c[i], c[(i + 1) % 4]
            segs.append(((x0, 0.005, z0), (x1, 0.005, z1), BOUNDS))
        return segs

    def draw(self, snap: TickSnapshot, tel: Telemetry, size: tuple[int, int]) -> None:
        ctx = self.ctx
        ctx.viewport = (0, 0, size[0], size[1])
        ctx.clear(*BACKGROUND, 1.0, depth=1.0)
        ctx.enable(ctx.DEPTH_TEST)
        mvp = self.camera.matrix(size[0] / size[1])
        self.last_mvp = mvp
        segs = self._floor(tel.stage)  # the engine's stage, from its telemetry
        bodies: list[
            tuple[npt.NDArray[np.floating], tuple[int, ...] | None, tuple[float, ...], int]
        ] = []
        for d in snap.dancers:
            color: tuple[float, ...] = (
                DANCER if len(snap.dancers) == 1 else _unit(tel.colour(d.dancer))
            )
            bodies.append((d.positions, tel.parents, color, tel.carrier))
            if d.target is None:
                continue
            mark = TARGET if len(snap.dancers) == 1 else color
            tx, tz = d.target
            segs.append(((tx, 0.0, tz), (tx, 2.0, tz), mark))
            r = float(d.mode_params.get("radius", 0.5))
            for k in range(24):
                a0, a1 = 2 * math.pi * k / 24, 2 * math.pi * (k + 1) / 24
                segs.append(
                    (
                        (tx + r * math.cos(a0), 0.01, tz + r * math.sin(a0)),
                        (tx + r * math.cos(a1), 0.01, tz + r * math.sin(a1)),
                        mark,
                    )
                )
        perf = snap.performer
        if perf is not None and perf.pose is not None:
            bodies.append((perf.pose, tel.performer_parents, PERFORMER, 0))
        elif perf is not None:
            px, pz = perf.position
            bodies.append((np.array([[px, 0.9, pz]]), None, PERFORMER, 0))
        for pos, parents, color, carrier in bodies:
            if parents is not None and len(parents) == len(pos):
                for p, j in bones(parents, carrier):
                    segs.append((tuple(pos[p]), tuple(pos[j]), color))
        data = np.array([[*a, *c, *b, *c] for a, b, c in segs], np.float32).reshape(-1, 6)
        vbo = ctx.buffer(data.tobytes())
        vao = ctx.vertex_array(self.lines, [(vbo, "3f 3f", "in_pos", "in_color")])
        _uniform(self.lines, "mvp").write(mvp.T.astype("f4").tobytes())
        vao.render(ctx.LINES)
        centers = np.concatenate(
            [
                np.hstack(
                    [np.asarray(p, np.float32), np.tile(np.array(c, np.float32), (len(p), 1))]
                )
                for p, _, c, _ in bodies
            ]
        )
        inst = ctx.buffer(centers.astype("f4").tobytes())
        svao = ctx.vertex_array(
            self.spheres,
            [(self.sphere, "3f", "in_vert"), (inst, "3f 3f/i", "in_center", "in_color")],
        )
        _uniform(self.spheres, "mvp").write(mvp.T.astype("f4").tobytes())
        _uniform(self.spheres, "radius").value = 0.045
        svao.render(ctx.TRIANGLES, vertices=self.n_sphere, instances=len(centers))
        for res in (vao, vbo, svao, inst):
            res.release()


def _unit(colour: tuple[int, int, int]) -> tuple[float, float, float]:
    """sRGB 0-255 as the 0-1 the shaders take."""
    return (colour[0] / 255, colour[1] / 255, colour[2] / 255)


def screenshot(
    source: Source,
    path: str,
    *,
    size: tuple[int, int] = PICTURE_SIZE,
    timeout: float = 10.0,
    settle: float = 0.0,
) -> tuple[npt.NDArray[np.float32], TickSnapshot]:
    """Render one frame offscreen (standalone EGL context) to ``path``, ``settle`` seconds
    after the first snapshot; returns the camera's matrix and the snapshot drawn."""
    import moderngl

    snap, tel = settled(source, timeout, settle)
    try:
        # The stubs type `backend` wrongly; it is the string naming the context provider.
        ctx = moderngl.create_standalone_context(backend="egl")  # type: ignore[arg-type]
    except Exception as e:
        raise OSError(
            f"no OpenGL for the 3D view ({e}); offscreen pictures need EGL and Mesa "
            "(Debian: libegl1 libegl-mesa0 libgl1-mesa-dri)"
        ) from e
    try:
        scene = Scene(ctx)
        fbo = ctx.framebuffer(
            color_attachments=[ctx.renderbuffer(size, samples=0)],
            depth_attachment=ctx.depth_renderbuffer(size),
        )
        fbo.use()
        scene.draw(snap, tel, size)
        pixels = np.frombuffer(fbo.read(components=3), np.uint8).reshape(size[1], size[0], 3)
        save_png(np.ascontiguousarray(pixels[::-1]), path)
        assert scene.last_mvp is not None
        return scene.last_mvp, snap
    finally:
        ctx.release()


def run(
    source: Source,
    control: Callable[[Request], object] | None = None,
    *,
    size: tuple[int, int] = WINDOW_SIZE,
    seconds: float | None = None,
    should_stop: Callable[[], bool] | None = None,
) -> int:
    """The interactive window at 60 fps until closed; ``control(request)`` takes space
    (pause, resume) and, in a replay, the timeline's keys (`frontends.timeline_request`),
    whose state the window's title says. Returns the frames drawn."""
    import moderngl
    import pygame

    scene: Scene | None = None
    dragging = False
    shown: list[tuple[TickSnapshot, Telemetry] | None] = [None]
    title = [""]

    def handle(ev: Any) -> None:
        nonlocal dragging
        cur = shown[0]
        if ev.type == pygame.KEYDOWN and control is not None and cur is not None:
            if ev.key == pygame.K_SPACE:
                request: Request | None = Resume() if cur[1].paused else Pause()
            else:
                request = timeline_request(pygame.key.name(ev.key), *cur)
            if request is not None:
                try:
                    control(request)
                except (OSError, ValueError) as e:
                    print(f"duet view3d: {e}")
        elif ev.type == pygame.MOUSEBUTTONDOWN and ev.button == 1:
            dragging = True
        elif ev.type == pygame.MOUSEBUTTONUP and ev.button == 1:
            dragging = False
        elif scene is not None and ev.type == pygame.MOUSEMOTION and dragging:
            scene.camera.drag(*ev.rel)
        elif scene is not None and ev.type == pygame.MOUSEWHEEL:
            scene.camera.zoom(ev.y)

    def draw(_: object) -> None:
        nonlocal scene
        if scene is None:  # the window's GL context exists from its first frame
            scene = Scene(moderngl.create_context())
        got = source()
        if got is not None:
            shown[0] = got
            scene.draw(*got, size)
            caption = " ".join(("Duet: 3D", timeline_caption(got[1]))).strip()
            if caption != title[0]:
                title[0] = caption
                pygame.display.set_caption(caption)

    return run_window(
        size, "Duet: 3D", draw, handle=handle, opengl=True, seconds=seconds, should_stop=should_stop
    )
