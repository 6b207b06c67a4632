"""Seeded single-view cameras around an object, with a virtual crop fitted to the object.

Camera poses follow MeshProcess's *floating* views (eval_protocol.md §3, "Partial point clouds"):
the camera sits on a random direction at radius 1.0 m plus U(±0.05) noise per axis, looks at the
origin plus U(±0.05) noise per axis, and rolls around its optical axis by a random up vector.

Deviation from MeshProcess (documented on purpose): MeshProcess renders a Kinect-like
1280×720 sensor (fx ≈ 608.7 px). At 1 m a 6 cm object covers only ~1–2 k pixels of such a sensor,
but the contract is 4096 points per view. We therefore use a *virtual crop*: the same optical
centre and orientation, but the image is a window of the (infinitely fine) image plane that just
contains the object's bounding sphere, sampled by a square-pixel grid whose longer side has
`grid` pixels (160 by default; the backends raise it automatically when a thin object gives fewer
hits than needed). The principal point is therefore generally *not* at the window centre. The
points remain exactly what a pinhole camera at that pose sees (same visible surface, same
occlusions); only the sampling density on the object differs from a real Kinect.

Conventions:
- Camera frame is OpenCV: x right, y down, z forward (optical axis).
- `Camera.rotation` is world-from-camera (its columns are the camera axes in world coordinates).
- `Camera.extrinsic_matrix()` is the 4×4 camera-from-world transform ``[Rᵀ | -Rᵀ p]`` (the
  usual computer-vision "extrinsics": ``x_cam = E @ x_world``); `Camera.pose_matrix()` is its inverse.
- Pixels are addressed (row, col) with row 0 at the top; pixel centres are at ``col + 0.5`` and
  ``row + 0.5`` in the intrinsics' pixel coordinates. Raster order is row-major.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from ragrasp.objects.asset import ObjectAsset

CAMERA_RADIUS = 1.0  # m, MeshProcess floating views
POSITION_NOISE = 0.05  # m, U(±0.05) per axis
TARGET_NOISE = 0.05  # m, U(±0.05) per axis
DEFAULT_GRID = 160  # pixels along the longer side of the virtual crop
MAX_GRID = 1024  # upper bound for the automatic densification


@dataclass(frozen=True)
class Intrinsics:
    """Pinhole intrinsics in pixels (square pixels: fx == fy for every crop we build)."""

    fx: float
    fy: float
    cx: float
    cy: float
    width: int
    height: int

    def matrix(self) -> np.ndarray:
        """The 3×3 calibration matrix K."""
        return np.array(
            [[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]], dtype=np.float64
        )

    @classmethod
    def from_matrix(cls, k: np.ndarray, width: int, height: int) -> "Intrinsics":
        k = np.asarray(k, dtype=np.float64)
        return cls(float(k[0, 0]), float(k[1, 1]), float(k[0, 2]), float(k[1, 2]), int(width), int(height))

    def pixel_rays_camera(self) -> np.ndarray:
        """(H*W, 3) un-normalised camera-frame rays ``((u-cx)/fx, (v-cy)/fy, 1)`` through every
        pixel centre, raster order (row-major, top row first)."""
        cols = (np.arange(self.width, dtype=np.float64) + 0.5 - self.cx) / self.fx
        rows = (np.arange(self.height, dtype=np.float64) + 0.5 - self.cy) / self.fy
        x, y = np.meshgrid(cols, rows)  # (H, W) each
        return np.stack([x.ravel(), y.ravel(), np.ones(x.size)], axis=1)


@dataclass(frozen=True, eq=False)
class Camera:
    """One pinhole camera. `position` (3,) world [m]; `rotation` (3,3) world-from-camera (OpenCV axes)."""

    position: np.ndarray
    rotation: np.ndarray
    intrinsics: Intrinsics

    def extrinsic_matrix(self) -> np.ndarray:
        """4×4 camera-from-world transform (``x_cam = E @ [x_world, 1]``)."""
        e = np.eye(4)
        e[:3, :3] = self.rotation.T
        e[:3, 3] = -self.rotation.T @ self.position
        return e

    def pose_matrix(self) -> np.ndarray:
        """4×4 world-from-camera transform (the camera's pose; inverse of `extrinsic_matrix`)."""
        t = np.eye(4)
        t[:3, :3] = self.rotation
        t[:3, 3] = self.position
        return t

    @property
    def forward(self) -> np.ndarray:
        """Optical axis (camera +z) in world coordinates."""
        return self.rotation[:, 2].copy()

    def pixel_directions(self) -> np.ndarray:
        """(H*W, 3) unit world-frame ray directions through every pixel centre, raster order."""
        rays = self.intrinsics.pixel_rays_camera() @ self.rotation.T
        return rays / np.linalg.norm(rays, axis=1, keepdims=True)

    def unproject(self, rows: np.ndarray, cols: np.ndarray, depth: np.ndarray) -> np.ndarray:
        """World points of pixel centres (rows, cols) at optical-axis depth `depth` [m]."""
        k = self.intrinsics
        x = (np.asarray(cols, dtype=np.float64) + 0.5 - k.cx) / k.fx
        y = (np.asarray(rows, dtype=np.float64) + 0.5 - k.cy) / k.fy
        d = np.asarray(depth, dtype=np.float64)
        p_cam = np.stack([x * d, y * d, d], axis=-1)
        return p_cam @ self.rotation.T + self.position

    def with_intrinsics(self, intrinsics: Intrinsics) -> "Camera":
        return replace(self, intrinsics=intrinsics)

    @classmethod
    def from_extrinsic(cls, extrinsic: np.ndarray, intrinsics: Intrinsics) -> "Camera":
        """Rebuild a camera from a camera-from-world 4×4 matrix."""
        e = np.asarray(extrinsic, dtype=np.float64)
        rot = e[:3, :3].T
        return cls(position=-rot @ e[:3, 3], rotation=rot, intrinsics=intrinsics)


def look_at_rotation(position: np.ndarray, target: np.ndarray, up: np.ndarray) -> np.ndarray:
    """World-from-camera rotation (OpenCV axes) looking from `position` at `target`; image 'up'
    (camera −y) is as close to `up` as possible. Raises ValueError if `up` is parallel to the view."""
    z = np.asarray(target, dtype=np.float64) - np.asarray(position, dtype=np.float64)
    z /= np.linalg.norm(z)
    x = np.cross(z, np.asarray(up, dtype=np.float64))
    nx = np.linalg.norm(x)
    if nx < 1e-6:
        raise ValueError("look_at_rotation: up vector is parallel to the viewing direction")
    x /= nx
    y = np.cross(z, x)
    return np.stack([x, y, z], axis=1)


def _unit_vector(rng: np.random.Generator) -> np.ndarray:
    while True:
        v = rng.normal(size=3)
        n = np.linalg.norm(v)
        if n > 1e-9:
            return v / n


def sample_camera_pose(
    rng: np.random.Generator,
    *,
    radius: float = CAMERA_RADIUS,
    position_noise: float = POSITION_NOISE,
    target_noise: float = TARGET_NOISE,
) -> tuple[np.ndarray, np.ndarray]:
    """One floating view: (position (3,), world-from-camera rotation (3,3)).

    position = uniform direction × radius + U(±position_noise)³; target = U(±target_noise)³;
    up = uniform random direction (redrawn if within ~8° of the viewing axis).
    """
    position = _unit_vector(rng) * radius + rng.uniform(-position_noise, position_noise, size=3)
    target = rng.uniform(-target_noise, target_noise, size=3)
    forward = (target - position) / np.linalg.norm(target - position)
    while True:
        up = _unit_vector(rng)
        if abs(float(up @ forward)) < 0.99:
            break
    return position, look_at_rotation(position, target, up)


def bounding_sphere(asset: ObjectAsset) -> tuple[np.ndarray, float]:
    """(centre, radius) of a sphere containing every part of `asset` (mesh vertices and, for
    primitive parts, the analytic primitive), centred on the AABB centre, 1 % margin."""
    vertices = np.concatenate([np.asarray(p.vertices, dtype=np.float64) for p in asset.parts])
    # the AABB of the vertices faces use (as trimesh's `bounds`), the radius over all of them; plain
    # numpy, so rendering a view needs no trimesh (`ragrasp grasp`'s start-up)
    used = np.concatenate([np.unique(p.faces) + off for p, off in
                           zip(asset.parts, np.cumsum([0] + [len(p.vertices) for p in asset.parts]))])  # fmt: skip
    lo, hi = vertices[used].min(axis=0), vertices[used].max(axis=0)
    centre = 0.5 * (lo + hi)
    radius = float(np.max(np.linalg.norm(vertices - centre, axis=1)))
    for part in asset.parts:
        prim = part.primitive
        if prim is None:
            continue
        size = np.asarray(prim.size, dtype=np.float64)
        if prim.kind in ("box", "ellipsoid"):
            reach = float(np.linalg.norm(size))  # box corner; ellipsoid bounded by its box
        elif prim.kind == "sphere":
            reach = float(size[0])
        elif prim.kind == "cylinder":
            reach = float(np.hypot(size[0], size[1]))
        else:  # capsule
            reach = float(size[0] + size[1])
        radius = max(radius, float(np.linalg.norm(np.asarray(prim.pos) - centre)) + reach)
    return centre, radius * 1.01


def _tangent_range(c_axis: float, cz: float, r: float) -> tuple[float, float]:
    """Range of a = x/z over a sphere (centre (c_axis, cz) in that plane's coordinates, radius r)
    seen from the origin: roots of (c_axis − a·cz)² = r²(1 + a²)."""
    denom = cz * cz - r * r
    root = r * np.sqrt(c_axis * c_axis + cz * cz - r * r)
    return (c_axis * cz - root) / denom, (c_axis * cz + root) / denom


def fit_intrinsics(
    position: np.ndarray,
    rotation: np.ndarray,
    centre: np.ndarray,
    radius: float,
    grid: int = DEFAULT_GRID,
) -> Intrinsics:
    """Virtual-crop intrinsics: the smallest image-plane window containing the projected
    bounding sphere, sampled with square pixels, `grid` pixels along its longer side."""
    if grid < 2:
        raise ValueError(f"grid must be >= 2 pixels, got {grid}")
    c = rotation.T @ (np.asarray(centre, dtype=np.float64) - np.asarray(position, dtype=np.float64))
    if c[2] <= radius * 1.05:
        raise ValueError(
            f"bounding sphere (radius {radius:.3f} m) is not entirely in front of the camera "
            f"(centre depth {c[2]:.3f} m): object too large for the {CAMERA_RADIUS} m camera sphere"
        )
    u0, u1 = _tangent_range(c[0], c[2], radius)
    v0, v1 = _tangent_range(c[1], c[2], radius)
    f = float(grid / max(u1 - u0, v1 - v0))
    width = max(1, int(np.ceil((u1 - u0) * f - 1e-6)))  # -1e-6: the longer side is exactly `grid`
    height = max(1, int(np.ceil((v1 - v0) * f - 1e-6)))
    return Intrinsics(fx=f, fy=f, cx=float(-u0 * f), cy=float(-v0 * f), width=width, height=height)


def view_seed_sequences(seed: int, n_views: int) -> tuple[list[np.random.SeedSequence], list[np.random.SeedSequence]]:
    """Independent (camera, subsample) seed sequences per view, so view k does not depend on
    `n_views` or on how many hits earlier views had."""
    cam_ss, sub_ss = np.random.SeedSequence(int(seed)).spawn(2)
    return cam_ss.spawn(n_views), sub_ss.spawn(n_views)


def sample_cameras(
    asset: ObjectAsset, n_views: int, seed: int, *, grid: int = DEFAULT_GRID
) -> list[Camera]:
    """`n_views` seeded floating cameras with intrinsics fitted to `asset`'s bounding sphere."""
    if n_views < 1:
        raise ValueError(f"n_views must be >= 1, got {n_views}")
    centre, radius = bounding_sphere(asset)
    cam_seqs, _ = view_seed_sequences(seed, n_views)
    cams = []
    for ss in cam_seqs:
        pos, rot = sample_camera_pose(np.random.default_rng(ss))
        cams.append(Camera(pos, rot, fit_intrinsics(pos, rot, centre, radius, grid)))
    return cams


def refit_grid(camera: Camera, asset: ObjectAsset, grid: int) -> Camera:
    """Same pose, crop refitted at a different grid density."""
    centre, radius = bounding_sphere(asset)
    return camera.with_intrinsics(fit_intrinsics(camera.position, camera.rotation, centre, radius, grid))
