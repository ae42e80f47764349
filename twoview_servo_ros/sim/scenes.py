"""Procedural scenes for the simulator, generated deterministically from a seed.

All geometry is in the ROS world frame with the target pose at the origin facing +X (X
forward, Y left, Z up, ground at Z = 0); every object stands in front of the target, X > 0, so
that it is seen from the paper's starts (ROS X from -20 to 0, looking roughly along +X).

- ``planar``: one large textured wall (60 x 12 m) facing the target camera at X = 9. Every
  feature lies on one plane: the homography's home ground, the epipolar model's degeneracy.
- ``general``: 30 textured pillars, boxes and standing panels scattered from X = 3 to 16 m
  over the target camera's field of view; no dominant plane.
- ``mixed``: the wall at X = 12 with 11 smaller objects from X = 4 to 10 m in front of it.
- ``photo``: the ``mixed`` layout (a wall at X = 12, 11 objects from X = 4 to 10 m) textured
  with real photographs instead of procedural shapes: collages of scikit-image's bundled
  sample images (:mod:`.photos`). The layout is drawn from the seed as ``mixed``'s is, but
  from its own stream, so ``photo`` and ``mixed`` of one seed place their objects differently.

Surfaces are triangle meshes with explicit UVs at a fixed texel density: a textured GEOM_BOX
would stretch its texture, and a mesh keeps the same texture scale on every face. Each face gets
its own region of a texture that is unique in the scene: a repeated texture would give ambiguous
matches. :func:`build_scene` is pure numpy (and cached: the textures take 1.5-3 s);
:func:`load_scene` creates the bodies in a pybullet client.

The layout and texture constants below were tuned with ``experiments/feature_probe.py``: texture
shapes from 0.25 to 2 m on the wall (0.08 to 0.6 m on objects), each octave covering 30 % of
the surface with 0.75 times the contrast of the one above. Finer or denser textures alias into
noise from the far starts (TinyRenderer has no mipmaps); coarser ones starve the near views.
"""
from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Optional

import numpy as np
from numpy.typing import ArrayLike

from .textures import multiscale_texture, write_png

SCENES = ('planar', 'general', 'mixed', 'photo')

#: ``(w_m, h_m, texels per metre, smallest shape m, largest shape m) -> (h, w, 3) uint8``: what
#: textures a surface; None is the procedural :func:`_texture` from the scene's generator
Texturer = Optional[Callable[[float, float, float, float, float], np.ndarray]]

# The ground is plain, so it is not drawn as a mesh: the renderer fills the background pixels
# below the horizon with GROUND_RGB and those above with SKY_RGB (TinyRenderer spends as much
# time on a full-screen plain plane as on all the textured bodies together).
GROUND_RGB = (128, 128, 122)
SKY_RGB = (206, 222, 240)
# Texel densities: the wall is seen from 9 m or more (at most ~60 px/m in the target image),
# the objects from 3 m (~180 px/m): nearest-texel sampling then magnifies by 1.6x at most.
WALL_PX_PER_M = 64.0
OBJECT_PX_PER_M = 112.0
WALL_SHAPE_M = (0.25, 2.0)
OBJECT_SHAPE_M = (0.08, 0.6)
OCTAVE_COVERAGE = 0.3
CONTRAST_DECAY = 0.75
MIXED_OBJECTS = 11
MIXED_WALL_X = 12.0
MIXED_OBJECT_X = (4.0, 10.0)
GENERAL_OBJECTS = 30
GENERAL_SCALE = 1.5


@dataclass(frozen=True, eq=False)
class MeshSpec:
    """A static triangle mesh, vertices in the world frame.

    vertices (N, 3) and normals (N, 3) in metres; uvs (N, 2) in [0, 1] with the OpenGL origin at
    the texture's bottom-left; indices (M, 3), counter-clockwise seen from outside; texture
    (h, w, 3) uint8 RGB or None for the plain colour ``rgba``.
    """

    name: str
    vertices: np.ndarray
    normals: np.ndarray
    uvs: np.ndarray
    indices: np.ndarray
    texture: np.ndarray | None = None
    rgba: tuple[float, float, float, float] = (1.0, 1.0, 1.0, 1.0)


@dataclass(frozen=True, eq=False)
class Scene:
    """A generated scene. ``wall_x`` is the X of the dominant plane (None when there is none).

    ``meshes`` are drawn in order (near to far); the ground Z = 0 and the sky are the plain
    colours ``ground_rgb`` / ``sky_rgb`` (uint8 RGB) painted behind them.
    """

    name: str
    seed: int
    meshes: tuple[MeshSpec, ...]
    wall_x: float | None = None
    ground_rgb: tuple[int, int, int] = GROUND_RGB
    sky_rgb: tuple[int, int, int] = SKY_RGB


class _MeshBuilder:
    """Accumulates textured quads into one mesh."""

    def __init__(self) -> None:
        self.v: list[np.ndarray] = []
        self.n: list[np.ndarray] = []
        self.uv: list[np.ndarray] = []
        self.idx: list[np.ndarray] = []
        self.count = 0

    def quad(self, bl: ArrayLike, br: ArrayLike, tr: ArrayLike, tl: ArrayLike,
             uv0: tuple[float, float], uv1: tuple[float, float], nu: int = 1,
             nv: int = 1) -> None:
        """A parallelogram given its corners (3,) as seen from its front, in nu x nv cells.

        ``uv0`` maps to the bottom-left corner and ``uv1`` to the top-right; the normal points
        to the viewer. Splitting bounds each triangle's bounding-box scan in TinyRenderer.
        """
        bl, br, tr, tl = (np.asarray(p, float) for p in (bl, br, tr, tl))
        if not np.allclose(tr, br + tl - bl):
            raise ValueError('quad corners must form a parallelogram')
        ex, ey = br - bl, tl - bl
        normal = np.cross(ex, ey)
        normal /= np.linalg.norm(normal)
        s, t = np.meshgrid(np.linspace(0.0, 1.0, nu + 1), np.linspace(0.0, 1.0, nv + 1))
        s, t = s.ravel(), t.ravel()
        self.v.append(bl + s[:, None] * ex + t[:, None] * ey)
        self.n.append(np.tile(normal, (len(s), 1)))
        self.uv.append(np.stack([uv0[0] + s * (uv1[0] - uv0[0]),
                                 uv0[1] + t * (uv1[1] - uv0[1])], axis=1))
        i, j = np.meshgrid(np.arange(nu), np.arange(nv))
        a = (j * (nu + 1) + i).ravel() + self.count
        b, c, d = a + 1, a + nu + 2, a + nu + 1
        self.idx.append(np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)]))
        self.count += len(s)

    def build(self, name: str, texture: np.ndarray | None,
              rgba: tuple[float, float, float, float] = (1.0, 1.0, 1.0, 1.0)) -> MeshSpec:
        # clip: a strip's summed edge lengths overshoot its perimeter by rounding
        uvs = np.clip(np.concatenate(self.uv), 0.0, 1.0)
        return MeshSpec(name, np.concatenate(self.v), np.concatenate(self.n), uvs,
                        np.concatenate(self.idx).astype(np.int32), texture, rgba)


def _texture(rng: np.random.Generator, w_m: float, h_m: float, ppm: float, min_m: float,
             max_m: float) -> np.ndarray:
    """A multiscale texture of w_m x h_m metres at ``ppm`` texels per metre, (h, w, 3)."""
    # multiples of 4 texels: OpenGL (the EGL renderer) reads RGB rows 4-byte aligned and
    # shears any other width into stripes
    w_px, h_px = (max(8, 4 * int(math.ceil(d * ppm / 4.0))) for d in (w_m, h_m))
    return multiscale_texture(rng, w_px, h_px, ppm, min_m, max_m,
                              octave_coverage=OCTAVE_COVERAGE,
                              contrast_decay=CONTRAST_DECAY)


def _textured(rng: np.random.Generator, texture: Texturer
              ) -> Callable[[float, float, float, float, float], np.ndarray]:
    """``texture``, or the procedural texture drawn from ``rng`` when it is None."""
    return texture if texture is not None else functools.partial(_texture, rng)


def wall(rng: np.random.Generator, x: float, width: float = 60.0,
         height: float = 12.0, texture: Texturer = None) -> MeshSpec:
    """A wall in the plane X = ``x`` facing -X (towards the target), centred on Y = 0."""
    b = _MeshBuilder()
    w2 = width / 2.0
    # seen from the front (looking +X) the viewer's right is -Y
    b.quad((x, w2, 0.0), (x, -w2, 0.0), (x, -w2, height), (x, w2, height), (0.0, 0.0),
           (1.0, 1.0), nu=16, nv=6)
    tex = _textured(rng, texture)(width, height, WALL_PX_PER_M, *WALL_SHAPE_M)
    return b.build('wall', tex)


def _side_strip(b: _MeshBuilder, corners: np.ndarray, z0: float, z1: float, u_total: float,
                v0: float, v1: float) -> None:
    """Vertical faces through the closed CCW (seen from above) ring ``corners`` (n, 2).

    Consecutive faces continue along the texture's u (one strip, one metre = 1 / u_total).
    """
    u = 0.0
    n = len(corners)
    for k in range(n):
        p, q = corners[k], corners[(k + 1) % n]
        length = float(np.hypot(*(q - p)))
        # going CCW around, the face seen from outside runs from p (left) to q (right)
        b.quad((p[0], p[1], z0), (q[0], q[1], z0), (q[0], q[1], z1), (p[0], p[1], z1),
               (u / u_total, v0), ((u + length) / u_total, v1), nv=max(1, int(z1 - z0)))
        u += length


def _ring(cx: float, cy: float, radii: tuple[float, float], yaw: float, n: int
          ) -> np.ndarray:
    """Corners (n, 2) CCW seen from above: a rectangle (n = 4) or a regular prism section."""
    if n == 4:
        hx, hy = radii
        local = np.array([[hx, -hy], [hx, hy], [-hx, hy], [-hx, -hy]])
    else:
        a = np.arange(n) * 2.0 * math.pi / n
        local = radii[0] * np.stack([np.cos(a), np.sin(a)], axis=1)
    c, s = math.cos(yaw), math.sin(yaw)
    return local @ np.array([[c, s], [-s, c]]) + np.array([cx, cy])


def box(rng: np.random.Generator, cx: float, cy: float, lx: float, ly: float, h: float,
        yaw: float, name: str, texture: Texturer = None) -> MeshSpec:
    """A box standing on the ground: four textured sides and a textured top."""
    ring = _ring(cx, cy, (lx / 2.0, ly / 2.0), yaw, 4)
    perim = 2.0 * (lx + ly)
    tex_w, tex_h = perim, h + max(lx, ly)
    b = _MeshBuilder()
    _side_strip(b, ring, 0.0, h, tex_w, 0.0, h / tex_h)
    # the top takes the texture's upper band: bottom-left corner seen from above is ring[3]
    b.quad((*ring[3], h), (*ring[0], h), (*ring[1], h), (*ring[2], h), (0.0, h / tex_h),
           (lx / tex_w, (h + ly) / tex_h))
    lo, hi = OBJECT_SHAPE_M
    sizes = (lo, min(hi, max(0.3, min(lx, ly, h))))
    return b.build(name, _textured(rng, texture)(tex_w, tex_h, OBJECT_PX_PER_M, *sizes))


def pillar(rng: np.random.Generator, cx: float, cy: float, r: float, h: float, sides: int,
           yaw: float, name: str, texture: Texturer = None) -> MeshSpec:
    """A regular prism standing on the ground, sides textured as one wrapped strip."""
    ring = _ring(cx, cy, (r, r), yaw, sides)
    perim = 2.0 * sides * r * math.sin(math.pi / sides)
    b = _MeshBuilder()
    _side_strip(b, ring, 0.0, h, perim, 0.0, 1.0)
    lo, hi = OBJECT_SHAPE_M
    sizes = (lo, min(hi, max(0.25, perim / 3.0)))
    return b.build(name, _textured(rng, texture)(perim, h, OBJECT_PX_PER_M, *sizes))


def panel(rng: np.random.Generator, cx: float, cy: float, w: float, h: float, yaw: float,
          name: str, texture: Texturer = None) -> MeshSpec:
    """A standing board from the ground to ``h`` whose front faces the heading ``yaw``.

    Seen from behind it is not drawn (TinyRenderer culls back faces), which is harmless
    here: every camera of interest is at X < the panel's X.
    """
    c, s = math.cos(yaw), math.sin(yaw)
    # the front normal is (c, s, 0); a viewer facing it has Z x normal on the right
    right = np.array([-s, c]) * (w / 2.0)
    p, q = np.array([cx, cy]) - right, np.array([cx, cy]) + right
    b = _MeshBuilder()
    b.quad((p[0], p[1], 0.0), (q[0], q[1], 0.0), (q[0], q[1], h), (p[0], p[1], h), (0.0, 0.0),
           (1.0, 1.0), nv=max(1, int(h)))
    return b.build(name, _textured(rng, texture)(w, h, OBJECT_PX_PER_M, *OBJECT_SHAPE_M))


def _scatter(rng: np.random.Generator, n: int, x_range: tuple[float, float],
             r_range: tuple[float, float], half_fov_tan: float = 0.6,
             margin: float = 0.6) -> list[np.ndarray]:
    """Up to ``n`` object footprints (x, y, radius) in the target camera's field of view.

    Footprints closer than ``margin`` to one another are rejected; the field of view is the
    target camera's (|Y| < X tan(hfov / 2)) widened by a metre on each side.
    """
    placed: list[np.ndarray] = []
    lo, hi = x_range
    for _ in range(50 * n):
        if len(placed) == n:
            break
        # X drawn with density ~ X: the field of view widens with depth
        x = math.sqrt(rng.uniform(lo * lo, hi * hi))
        y = rng.uniform(-1.0, 1.0) * (x * half_fov_tan + 1.0)
        r = rng.uniform(*r_range)
        if all(math.hypot(x - o[0], y - o[1]) > r + o[2] + margin for o in placed):
            placed.append(np.array([x, y, r]))
    return placed


def _objects(rng: np.random.Generator, n: int, x_range: tuple[float, float],
             scale: float = 1.0, texture: Texturer = None) -> list[MeshSpec]:
    """A mix of pillars, boxes and panels placed by :func:`_scatter`; ``scale`` sizes them,
    ``texture`` textures them (None: procedural, from ``rng``)."""
    out = []
    r_range = (0.15 * scale, 0.7 * scale)
    for k, (x, y, r) in enumerate(_scatter(rng, n, x_range, r_range)):
        kind = rng.choice(3, p=[0.4, 0.4, 0.2])
        yaw = rng.uniform(-math.pi, math.pi)
        if kind == 0:
            out.append(pillar(rng, x, y, min(r, 0.45 * scale), scale * rng.uniform(1.2, 3.5),
                              int(rng.integers(6, 13)), yaw, f'pillar{k}', texture))
        elif kind == 1:
            lx, ly = 2.0 * r * rng.uniform(0.6, 1.0), 2.0 * r * rng.uniform(0.6, 1.0)
            out.append(box(rng, x, y, lx, ly, scale * rng.uniform(0.4, 2.2), yaw, f'box{k}',
                           texture))
        else:
            # faces the target camera within +-50 deg, so all starts see its front
            yaw = math.atan2(-y, -x) + rng.uniform(-0.9, 0.9)
            out.append(panel(rng, x, y, 2.0 * r * rng.uniform(1.0, 1.6),
                             scale * rng.uniform(0.9, 2.2), yaw, f'panel{k}', texture))
    return out


@functools.lru_cache(maxsize=8)
def build_scene(name: str = 'mixed', seed: int = 0) -> Scene:
    """Generate scene ``name`` (one of :data:`SCENES`) from ``seed``; the same pair, the same
    scene. Cached: the arrays are shared, so they are made read-only."""
    if name not in SCENES:
        raise ValueError(f'unknown scene {name!r}; expected one of {SCENES}')
    # the scene name salts the stream so 'planar' and 'mixed' walls differ for one seed
    rng = np.random.default_rng([int(seed), SCENES.index(name)])
    wall_x = None
    meshes = []
    if name == 'planar':
        wall_x = 9.0
        meshes.append(wall(rng, wall_x))
    elif name == 'general':
        meshes += _objects(rng, GENERAL_OBJECTS, (3.0, 16.0), GENERAL_SCALE)
    elif name == 'photo':
        from .photos import PhotoTexturer  # scikit-image: only this scene needs it
        # the photographs come from a stream of their own: the layout's draws stay put
        photos = PhotoTexturer(np.random.default_rng([int(seed), SCENES.index(name), 1]))
        wall_x = MIXED_WALL_X
        objects = _objects(rng, MIXED_OBJECTS, MIXED_OBJECT_X, texture=photos)
        meshes += [wall(rng, wall_x, texture=photos)] + objects
    else:
        wall_x = MIXED_WALL_X
        objects = _objects(rng, MIXED_OBJECTS, MIXED_OBJECT_X)
        meshes += [wall(rng, wall_x)] + objects
    # Drawing order = creation order. TinyRenderer shades a fragment only if it passes the
    # depth test, so drawing near to far (objects, then the wall) avoids shading hidden pixels.
    meshes.sort(key=lambda m: float(np.min(m.vertices[:, 0])))
    for m in meshes:
        for arr in (m.vertices, m.normals, m.uvs, m.indices, m.texture):
            if arr is not None:
                arr.flags.writeable = False
    return Scene(name, int(seed), tuple(meshes), wall_x)


def write_obj(path: str | Path, mesh: MeshSpec) -> None:
    """Write ``mesh`` as a Wavefront OBJ with positions, UVs and normals (1-based indices)."""
    lines = [f'# {mesh.name}']
    lines += [f'v {x:.6f} {y:.6f} {z:.6f}' for x, y, z in mesh.vertices]
    lines += [f'vt {u:.6f} {v:.6f}' for u, v in mesh.uvs]
    lines += [f'vn {x:.6f} {y:.6f} {z:.6f}' for x, y, z in mesh.normals]
    lines += ['f ' + ' '.join(f'{i}/{i}/{i}' for i in tri + 1) for tri in mesh.indices]
    Path(path).write_text('\n'.join(lines) + '\n')


def load_scene(scene: Scene, client: int, work_dir: str | Path) -> tuple[int, list[int]]:
    """Create the scene in pybullet client ``client``: ``(ground body, [mesh bodies])``.

    The ground is an infinite collision plane without a visual (see :data:`GROUND_RGB`); the
    meshes are visual only (the robot drives in the free space before them). Meshes go through
    OBJ files and textures through PNG files in ``work_dir``, which may be deleted afterwards
    (pybullet keeps what it loaded): the EGL renderer cannot draw meshes given as vertex
    lists, only meshes from files.
    """
    import pybullet as p

    work_dir = Path(work_dir)
    plane = p.createCollisionShape(p.GEOM_PLANE, physicsClientId=client)
    # without a visual shape pybullet would draw the collision plane (a checkerboard); a fully
    # transparent visual is skipped by the renderer, at no cost
    hidden = p.createVisualShape(p.GEOM_BOX, halfExtents=[0.01] * 3, rgbaColor=[0.0] * 4,
                                 physicsClientId=client)
    ground_body = p.createMultiBody(0.0, plane, hidden, physicsClientId=client)
    bodies = []
    for k, m in enumerate(scene.meshes):
        obj = work_dir / f'{k:02d}_{m.name}.obj'
        write_obj(obj, m)
        vs = p.createVisualShape(p.GEOM_MESH, fileName=str(obj), meshScale=[1.0, 1.0, 1.0],
                                 rgbaColor=list(m.rgba), specularColor=[0.0, 0.0, 0.0],
                                 physicsClientId=client)
        body = p.createMultiBody(0.0, -1, vs, physicsClientId=client)
        if m.texture is not None:
            png = work_dir / f'{k:02d}_{m.name}.png'
            write_png(png, m.texture, level=1)  # a scratch file: fast beats small
            tex = p.loadTexture(str(png), physicsClientId=client)
            p.changeVisualShape(body, -1, textureUniqueId=tex, physicsClientId=client)
        bodies.append(body)
    return ground_body, bodies
