"""Rendering and the differentiable opening metrics (float64)."""

from __future__ import annotations

import cv2
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxlips import (
    Camera,
    MouthOutline,
    mouth_mesh,
    natural_box,
    profile_metrics,
    raster_mask,
    raster_metrics,
    render_frame,
    render_frames,
    write_video,
)


@pytest.fixture(scope="module")
def mesh():
    return mouth_mesh("coarse")


def opened(mesh, height=0.004):
    """Positions with the lips parted by a smooth bump: a lens-shaped opening corner to corner."""
    x = mesh.nodes.copy()
    w = mesh.mouth_width
    inside = np.abs(x[:, 0]) < w / 2
    bump = np.where(inside, height * (1 - (2 * x[:, 0] / w) ** 2), 0.0) * np.exp(-np.abs(x[:, 1]) / 0.01)
    up, lo = x[:, 1] > 1e-4, x[:, 1] < -1e-4
    x[up, 1] += bump[up]
    x[lo, 1] -= bump[lo]
    return x


def broken(mesh):
    return np.ones(len(mesh.saliva_elements))


def hard_metrics(img, box_w):
    dark = img.sum(-1) < 150
    ys, xs = np.nonzero(dark)
    if not len(xs):
        return 0.0, 0.0, 0.0
    return dark.sum() / box_w**2, (xs.max() - xs.min() + 1) / box_w, (ys.max() - ys.min() + 1) / box_w


def polygon_area(mesh, x):
    up, lo = x[mesh.upper_contour, :2], x[mesh.lower_contour, :2]
    poly = np.concatenate([up, lo[::-1]])
    return 0.5 * abs(np.dot(poly[:, 0], np.roll(poly[:, 1], -1)) - np.dot(poly[:, 1], np.roll(poly[:, 0], -1)))


def test_hard_render_shows_the_opening_and_hides_broken_saliva(mesh):
    cam = Camera.around_mouth(mesh, 320)
    rest = render_frame(mesh, mesh.nodes, None, cam)
    assert rest.shape == (cam.height, cam.width, 3) and rest.dtype == np.uint8
    x = opened(mesh)
    intact = render_frame(mesh, x, np.zeros(len(mesh.saliva_elements)), cam)
    gone = render_frame(mesh, x, broken(mesh), cam)
    box_w = natural_box(mesh, cam)[2]
    a_intact, a_gone = hard_metrics(intact, box_w)[0], hard_metrics(gone, box_w)[0]
    assert a_gone > 0.08 and a_intact < 0.2 * a_gone  # intact strands cover most of the opening
    assert hard_metrics(rest, box_w)[0] < 0.005  # closed mouth: at most the thin unglued slits


def test_soft_metrics_agree_with_the_hard_render(mesh):
    x = opened(mesh)
    d = broken(mesh)
    cam = Camera.around_mouth(mesh, 480)
    box_w = natural_box(mesh, cam)[2]
    a, w, h = hard_metrics(render_frame(mesh, x, d, cam), box_w)
    out = MouthOutline.of(mesh)
    pm = {k: float(v) for k, v in profile_metrics(out, jnp.asarray(x), jnp.asarray(d)).items()}
    assert pm["count"] == 1
    assert abs(pm["area"] - a) < 0.03 * 1.0  # area within 3 % of the mouth-width² scale
    assert abs(pm["width"] - w) < 0.02 and abs(pm["height"] - h) < 0.02
    rm = {k: float(v) for k, v in raster_metrics(out, jnp.asarray(x), jnp.asarray(d), Camera.around_mouth(mesh, 200)).items()}
    assert abs(rm["total_area"] - a) < 0.03 and abs(rm["total_width"] - w) < 0.02 and abs(rm["total_height"] - h) < 0.02


def test_count_comes_from_the_intact_strands(mesh):
    x = opened(mesh)
    d = broken(mesh)
    out = MouthOutline.of(mesh)
    front = np.asarray(out.strand_weight).argmax(axis=1)[np.asarray(out.has_strand)]
    mid = front[len(front) // 2]
    d2 = d.copy()
    d2[mid] = 0.0  # one intact front strand in the middle: two openings
    m1 = profile_metrics(out, jnp.asarray(x), jnp.asarray(d))
    m2 = profile_metrics(out, jnp.asarray(x), jnp.asarray(d2))
    assert float(m1["count"]) == 1 and float(m2["count"]) == 2
    assert float(m2["area"]) < 0.6 * float(m1["area"])  # the largest of two is about half
    assert float(m2["total_area"]) < float(m1["total_area"])


def test_raster_converges_to_the_polygon_as_it_sharpens(mesh):
    x = opened(mesh)
    d = broken(mesh)
    out = MouthOutline.of(mesh)
    cam = Camera.around_mouth(mesh, 240)
    exact = polygon_area(mesh, x) / mesh.mouth_width**2
    errors = []
    for sharp in (4.0, 2.0, 1.0, 0.5):
        m = raster_metrics(out, jnp.asarray(x), jnp.asarray(d), cam, sharpness=sharp)
        errors.append(abs(float(m["total_area"]) - exact))
    assert errors[-1] < 0.01 * exact
    assert all(b <= a * 1.05 for a, b in zip(errors, errors[1:]))  # non-increasing, up to noise


@pytest.mark.parametrize("metric", ["area", "width", "height", "total_area"])
def test_profile_metric_jvp_matches_finite_differences(mesh, metric):
    x0 = jnp.asarray(opened(mesh, 0.003))
    d = jnp.asarray(broken(mesh) * 0.9)
    out = MouthOutline.of(mesh)
    direction = jnp.asarray(np.random.default_rng(0).normal(scale=1e-3, size=x0.shape))
    f = lambda s: profile_metrics(out, x0 + s * direction, d)[metric]  # noqa: E731
    _, tangent = jax.jvp(f, (0.0,), (1.0,))
    h = 1e-4
    fd = (f(h) - f(-h)) / (2 * h)
    assert abs(float(tangent)) > 0
    assert abs(float(tangent) - float(fd)) <= 1e-4 * abs(float(fd)), (tangent, fd)


def test_raster_mask_jvp_matches_finite_differences(mesh):
    x0 = jnp.asarray(opened(mesh, 0.003))
    d = jnp.asarray(broken(mesh))
    out = MouthOutline.of(mesh)
    cam = Camera.around_mouth(mesh, 64)
    pix = jnp.asarray(cam.pixel_centres().reshape(-1, 2))
    direction = jnp.asarray(np.random.default_rng(1).normal(scale=1e-3, size=x0.shape))
    f = lambda s: jnp.sum(raster_mask(out, x0 + s * direction, d, pix, cam.pixel))  # noqa: E731
    _, tangent = jax.jvp(f, (0.0,), (1.0,))
    h = 1e-5
    fd = (f(h) - f(-h)) / (2 * h)
    assert abs(float(tangent) - float(fd)) <= 1e-4 * abs(float(fd))


def test_video_round_trip_and_auto_box(mesh, tmp_path):
    from analysis import auto_box, extract

    cam = Camera.around_mouth(mesh, 320)
    frames = [mesh.nodes] * 4 + [opened(mesh, h) for h in (0.001, 0.002, 0.003, 0.004)]
    damage = [np.zeros(len(mesh.saliva_elements))] * 4 + [broken(mesh)] * 4
    path = tmp_path / "mouth.mp4"
    n = write_video(path, render_frames(mesh, np.asarray(frames), np.asarray(damage), cam), fps=30)
    cap = cv2.VideoCapture(str(path))
    assert n == 8 and int(cap.get(cv2.CAP_PROP_FRAME_COUNT)) == 8
    cap.release()
    box = natural_box(mesh, cam)
    found = auto_box(str(path)).box
    assert abs(found.w - box[2]) <= 0.05 * box[2]
    assert abs(found.x - box[0]) <= 0.05 * box[2]
    curves = extract(str(path), box="auto")
    assert list(curves.count[:4]) == [0, 0, 0, 0] and all(curves.count[5:] == 1)
    assert np.all(np.diff(curves.area[4:]) > 0)


def test_write_video_refuses_nothing(tmp_path):
    from jaxlips import JaxlipsError

    with pytest.raises(JaxlipsError, match="no frames to write"):
        write_video(tmp_path / "x.mp4", [], fps=30)
    assert not (tmp_path / "x.mp4").exists()
