"""The hard render (what a camera sees): NumPy + OpenCV, not differentiable.

The front faces of skin, lips and *intact* saliva (damage < ½) are filled far to near with Lambert
shading in skin / lip / saliva tones; wherever no face projects (the opening between the parted
lips) the dark mouth cavity shows. Frames are BGR uint8 (OpenCV order).
"""

from __future__ import annotations

import numpy as np
from jaxtyping import ArrayLike

from jaxlips.lips.mesh import LOWER_LIP, SALIVA, SKIN, UPPER_LIP, LipMesh
from jaxlips.render.camera import Camera

__all__ = ["render_frame", "render_frames"]

# BGR base colours (OpenCV order)
_COLOURS = {
    SKIN: np.array([120.0, 160.0, 215.0]),
    UPPER_LIP: np.array([95.0, 90.0, 185.0]),
    LOWER_LIP: np.array([95.0, 90.0, 185.0]),
    SALIVA: np.array([205.0, 200.0, 225.0]),
}
_CAVITY = (30, 18, 35)
_LIGHT = np.array([0.25, 0.45, 1.0]) / np.linalg.norm([0.25, 0.45, 1.0])


def _saliva_index_of_faces(mesh: LipMesh) -> np.ndarray:
    """(Q,) index into ``saliva_elements`` of each front face, −1 for tissue faces."""
    lookup = np.full(mesh.num_elements, -1)
    lookup[mesh.saliva_elements] = np.arange(len(mesh.saliva_elements))
    return lookup[mesh.front_face_element]


def render_frame(
    mesh: LipMesh,
    positions: ArrayLike,
    damage: ArrayLike | None = None,
    camera: Camera | None = None,
    *,
    _face_saliva: np.ndarray | None = None,
) -> np.ndarray:
    """Render one frame: (height, width, 3) uint8 BGR image.

    Args:
        mesh: the mouth mesh.
        positions: (N, 3) deformed node positions (m).
        damage: (S,) saliva damage in [0, 1]; strands with damage ≥ ½ are not drawn (default: intact).
        camera: default :meth:`Camera.around_mouth`.
    """
    import cv2

    camera = camera or Camera.around_mouth(mesh)
    x = np.asarray(positions, dtype=np.float64)
    if x.shape != (mesh.num_nodes, 3):
        raise ValueError(f"positions must have shape ({mesh.num_nodes}, 3), got {x.shape}")
    face_saliva = _saliva_index_of_faces(mesh) if _face_saliva is None else _face_saliva
    keep = np.ones(len(mesh.front_faces), bool)
    if damage is not None:
        d = np.asarray(damage)
        keep &= ~((face_saliva >= 0) & (d[np.maximum(face_saliva, 0)] >= 0.5))
    faces = mesh.front_faces[keep]
    bodies = mesh.front_face_body[keep]
    quads = x[faces]  # (Q, 4, 3)
    normal = np.cross(quads[:, 2] - quads[:, 0], quads[:, 3] - quads[:, 1])
    normal /= np.maximum(np.linalg.norm(normal, axis=1, keepdims=True), 1e-30)
    shade = 0.35 + 0.65 * np.clip(normal @ _LIGHT, 0.0, 1.0)
    order = np.argsort(quads[:, :, 2].mean(axis=1), kind="stable")  # far first (painter's algorithm)
    img = np.empty((camera.height, camera.width, 3), np.uint8)
    img[:] = _CAVITY
    shift = 4
    pts = np.round(camera.project(quads) * (1 << shift)).astype(np.int32)
    for q in order:
        colour = tuple(float(c) for c in np.clip(_COLOURS[int(bodies[q])] * shade[q], 0, 255))
        cv2.fillConvexPoly(img, pts[q], colour, lineType=cv2.LINE_8, shift=shift)
    return img


def render_frames(
    mesh: LipMesh, positions: ArrayLike, damage: ArrayLike | None = None, camera: Camera | None = None
) -> Iterable[np.ndarray]:
    """Yield :func:`render_frame` for each frame of (F, N, 3) positions and (F, S) damage."""
    camera = camera or Camera.around_mouth(mesh)
    face_saliva = _saliva_index_of_faces(mesh)
    positions = np.asarray(positions)
    for f in range(len(positions)):
        d = None if damage is None else np.asarray(damage[f])
        yield render_frame(mesh, positions[f], d, camera, _face_saliva=face_saliva)


