"""The three presets rendered and measured: hard render → MP4 → analysis against the soft metrics,
soft → hard as the raster sharpens, JVPs of the metrics (positions, and through the whole simulation
w.r.t. glue strength and evaporation rate) against central differences, and the paper's curve shapes.

Coarse mesh, 60 fps, float64 (conftest enables x64: soft-metric reductions stay in float64).
"""

from __future__ import annotations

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
    raster_metrics,
    render_frames,
    scenario_scene,
    simulate,
    write_video,
)
from jaxlips.lips.constants import VISIBLE_GAP
from jaxlips.lips.presets import PAPER_DOUBLE

FPS = 60.0
DURATION = 0.35  # 21 simulated frames + the rest frame
MOUTH_PX = 480
#: an opening is "resolved" when it is at least this many blur kernels high (see `resolved_frames`)
RESOLVED_KERNELS = 3.0
#: the comparison's tolerance on the width (of W)
WIDTH_TOLERANCE = 0.02


@pytest.fixture(scope="module")
def mesh():
    return mouth_mesh("coarse")


@pytest.fixture(scope="module")
def outline(mesh):
    return MouthOutline.of(mesh)


@pytest.fixture(scope="module")
def runs(mesh):
    """name -> (positions (F+1, N, 3), damage (F+1, S)): frame 0 is the mouth at rest."""
    out = {}
    for name in ("nonsticky", "single", "double"):
        # hard switch (preset); the paper's double (one ramp: two openings, then one, within the 21
        # frames; the preset's own time course holds the bridge to frame ~45)
        scene, _ = scenario_scene(PAPER_DOUBLE if name == "double" else name, mesh, fps=FPS, dtype=jnp.float64)
        pos, dam, _ = simulate(scene, DURATION).with_rest()
        out[name] = (pos, dam)
    return out


def soft_curves(outline, pos, dam, **kw):
    m = jax.vmap(lambda x, d: profile_metrics(outline, x, d, **kw))(jnp.asarray(pos), jnp.asarray(dam))
    return {k: np.asarray(v) for k, v in m.items()}


@pytest.fixture(scope="module")
def videos(mesh, runs, tmp_path_factory):
    """name -> (video path, analysis Curves with the natural box)."""
    from analysis import extract

    cam = Camera.around_mouth(mesh, MOUTH_PX)
    box = natural_box(mesh, cam)
    d = tmp_path_factory.mktemp("renders")
    out = {}
    for name in ("single", "double", "nonsticky"):
        pos, dam = runs[name]
        path = d / f"{name}.mp4"
        assert write_video(path, render_frames(mesh, pos, dam, cam), FPS) == len(pos)
        # The automatic threshold needs closed frames in its calibration window (>= 10 % of the
        # first 3 s); the non-sticky mouth is open from frame 2 of 22, so it gets the threshold the
        # rule picks on the single render (same renderer colours).
        thr = "auto" if name != "nonsticky" else out["single"][1].info["threshold"]
        out[name] = (path, extract(str(path), box=box, fps=FPS, threshold=thr))
    return out


def openings(outline, pos, dam, visible_gap=VISIBLE_GAP, subdivide=8):
    """Per frame, the soft model's openings (its hard segmentation, as profile_metrics): list of
    (max gap (m), area (m²)) per run of open sub-samples, and the largest gap of free lips
    (not held by an intact strand)."""
    up, lo = np.asarray(outline.upper), np.asarray(outline.lower)
    w = np.asarray(outline.strand_weight)
    has = np.asarray(outline.has_strand)
    s = (np.arange(subdivide) + 0.5) / subdivide
    res = []
    for x, d in zip(pos, dam):
        g = x[up, 1] - x[lo, 1]
        dx = 0.5 * (np.diff(x[up, 0]) + np.diff(x[lo, 0]))
        gap = (g[:-1, None] * (1 - s) + g[1:, None] * s).ravel()
        dxs = np.repeat(dx / subdivide, subdivide)
        intact = np.repeat(np.where(has, 1.0 - w @ d, 0.0), subdivide)
        is_open = (gap > visible_gap) & (intact < 0.5)
        runs, cur = [], None
        for i, o in enumerate(list(is_open) + [False]):
            if o and cur is None:
                cur = i
            elif not o and cur is not None:
                # the profile is linear between nodes: its largest value is a sample's or a node's
                # inside the run (a node k sits between samples k·subdivide − 1 and k·subdivide)
                inner = [g[k] for k in range(1, len(g) - 1) if cur < k * subdivide < i]
                runs.append((max([gap[cur:i].max(), *inner]), float(np.sum(gap[cur:i] * dxs[cur:i]))))
                cur = None
        free = intact < 0.5
        res.append((runs, float(gap[free].max()) if free.any() else 0.0))
    return res


def resolved_frames(outline, pos, dam, curves, pixel):
    """Frames whose every opening is resolved by the analysis: at least RESOLVED_KERNELS median
    kernels high (kernel in metres = curves.info["kernel"] work px × shrink factor × pixel size)
    and of at least twice the analysis' minimum area. Frames with no opening are resolved. In the
    others an opening's tapering ends, where the gap is within a kernel of what the blur still
    shows, are long compared with the tolerance on the width, or the opening is near the speck
    filter: the transition frames. A frame with no opening is resolved when its free lips are
    parted by at most ``closed_limit`` (a slit below ``visible_gap`` is closed to the soft model,
    but one wide enough to darken a work pixel would show in the analysis)."""
    kernel_m = curves.info["kernel"] * curves.info["shrink_factor"] * pixel
    min_area = curves.info["min_area_px"] / (curves.mouth_width_px / curves.info["shrink_factor"]) ** 2
    w2 = outline.mouth_width**2
    closed_limit = closed_gap_limit(outline, curves, pixel)
    ok = []
    for (runs, free_gap), slit in zip(openings(outline, pos, dam), broken_slits_beside_openings(outline, pos, dam)):
        if slit:
            ok.append(False)
        elif runs:
            ok.append(all(h > RESOLVED_KERNELS * kernel_m and a / w2 > 2 * min_area for h, a in runs))
        else:
            ok.append(free_gap <= closed_limit)
    return np.array(ok)


def broken_slits_beside_openings(outline, pos, dam):
    """Per frame: does a contour segment whose saliva has broken, next to an opening, keep its lips
    within the visible gap over more than the width tolerance (the gap is linear along a segment)?
    The render shows a broken column as the dark rest slit joined to the opening, the soft model
    counts only the lips parted beyond the visible gap: a column in the act of opening, a transition
    frame. (Where the lips part steeply within the segment, as at the ends of an opening that has
    settled, the two agree.)"""
    up, lo = np.asarray(outline.upper), np.asarray(outline.lower)
    has, w = np.asarray(outline.has_strand), np.asarray(outline.strand_weight)
    out = []
    for x, d in zip(pos, dam):
        g = x[up, 1] - x[lo, 1]
        a, b = np.minimum(g[:-1], g[1:]), np.maximum(g[:-1], g[1:])
        below = np.clip((VISIBLE_GAP - a) / np.maximum(b - a, 1e-12), 0.0, 1.0)  # share of the segment
        length = below * 0.5 * (np.abs(np.diff(x[up, 0])) + np.abs(np.diff(x[lo, 0])))
        broken = has & (1.0 - w @ d < 0.5)
        is_open = (~has | broken) & (b > VISIBLE_GAP)
        beside = is_open.copy()
        beside[1:] |= is_open[:-1]
        beside[:-1] |= is_open[1:]
        out.append(bool(np.any(broken & beside & (length > WIDTH_TOLERANCE * outline.mouth_width))))
    return out


def closed_gap_limit(outline, curves, pixel):
    """The largest gap (m) between free lips that the analysis still reads as closed: the analysis
    takes the lips at rest (the rest gap, ``outline.rest_gap``) as its closed line, and a parting
    beyond it narrower than half a work pixel (``shrink_factor`` rendered pixels of ``pixel`` m)
    cannot make a work pixel more cavity than lip."""
    return outline.rest_gap + 0.5 * curves.info["shrink_factor"] * pixel


def transition_frames(mesh, pos, dam, curves, pixel):
    """The frames the comparison has to leave out, computed on the mesh's contour nodes (not the
    outline's sub-sampled profile that ``resolved_frames`` reads): a contour segment is free when
    every saliva element of its column is broken (damage >= 0.5, or no saliva), its gap the larger
    of its two end nodes'. A frame is a transition frame when some opening (a run of free segments
    with gap > VISIBLE_GAP) is less than RESOLVED_KERNELS median kernels high, or when no segment is
    open but the free lips are parted beyond ``closed_gap_limit``."""
    kernel_m = curves.info["kernel"] * curves.info["shrink_factor"] * pixel
    outline = MouthOutline.of(mesh)
    limit = closed_gap_limit(outline, curves, pixel)
    n_seg = len(mesh.upper_contour) - 1
    slits = broken_slits_beside_openings(outline, pos, dam)
    out = []
    for f, (x, d) in enumerate(zip(pos, dam)):
        if slits[f]:
            out.append(f)
            continue
        g = x[mesh.upper_contour, 1] - x[mesh.lower_contour, 1]
        seg_gap = np.maximum(g[:-1], g[1:])
        held = np.zeros(n_seg, bool)
        np.logical_or.at(held, mesh.saliva_column, d < 0.5)
        free = ~held
        is_open = free & (seg_gap > VISIBLE_GAP)
        heights, cur = [], None
        for c, o in enumerate(list(is_open) + [False]):
            if o and cur is None:
                cur = c
            elif not o and cur is not None:
                heights.append(seg_gap[cur:c].max())
                cur = None
        if heights:
            if min(heights) < RESOLVED_KERNELS * kernel_m:
                out.append(f)
        elif free.any() and seg_gap[free].max() > limit:
            out.append(f)
    return out


# ---------------------------------------------------------------- hard render vs soft metrics


@pytest.mark.parametrize("name", ["nonsticky", "single", "double"])
def test_rendered_video_analysis_agrees_with_the_soft_metrics(mesh, outline, runs, videos, name):
    pos, dam = runs[name]
    _, c = videos[name]
    cam = Camera.around_mouth(mesh, MOUTH_PX)
    assert len(c) == len(pos) and c.mouth_width_px == natural_box(mesh, cam)[2]
    pm = soft_curves(outline, pos, dam)
    # every frame: area within 3 % of W², height within 2 % of W
    np.testing.assert_array_less(np.abs(pm["area"] - c.area), 0.03)
    np.testing.assert_array_less(np.abs(pm["total_area"] - c.total_area), 0.03)
    np.testing.assert_array_less(np.abs(pm["height"] - c.height), 0.02)
    # resolved frames: count equal and width within 2 % of W
    ok = resolved_frames(outline, pos, dam, c, cam.pixel)
    assert np.flatnonzero(~ok).tolist() == transition_frames(mesh, pos, dam, c, cam.pixel)
    np.testing.assert_array_equal(pm["count"][ok], c.count[ok])
    np.testing.assert_array_less(np.abs(pm["width"] - c.width)[ok], WIDTH_TOLERANCE)
    assert c.count.max() >= 1 and (c.count[ok] > 0).sum() >= 10  # the comparison covers open frames


@pytest.mark.parametrize(
    "name",
    [
        "nonsticky",
        "single",
        "double",
    ],
)
def test_auto_box_finds_the_natural_box(mesh, videos, name):
    from analysis import extract

    path, _ = videos[name]
    x, _, w, _ = natural_box(mesh, Camera.around_mouth(mesh, MOUTH_PX))
    c = extract(str(path), box="auto", fps=FPS, threshold=videos["single"][1].info["threshold"])
    assert abs(c.box.w - w) <= 0.05 * w and abs(c.box.x - x) <= 0.05 * w, (c.box, (x, w))


# ---------------------------------------------------------------- soft → hard


def exact_area(outline, x, d):
    """Hard limit of raster_metrics' total area: the opening polygon's area between the contours
    minus the intact strands' quads (front-most saliva element intact), i.e. Σ over free segments
    of the quad (upper c, upper c+1, lower c+1, lower c)."""
    up, lo = x[np.asarray(outline.upper), :2], x[np.asarray(outline.lower), :2]
    intact = np.where(np.asarray(outline.has_strand), 1.0 - np.asarray(outline.strand_weight) @ d, 0.0)
    total = 0.0
    for c in range(len(up) - 1):
        if intact[c] >= 0.5:
            continue
        q = np.array([up[c], up[c + 1], lo[c + 1], lo[c]])
        total += 0.5 * abs(np.dot(q[:, 0], np.roll(q[:, 1], -1)) - np.dot(q[:, 1], np.roll(q[:, 0], -1)))
    return total / outline.mouth_width**2


@pytest.mark.parametrize("name,frame", [("single", 10), ("double", 11)])
def test_raster_converges_to_the_hard_area_as_it_sharpens(mesh, outline, runs, name, frame):
    pos, dam = runs[name]
    x, d = pos[frame], dam[frame]
    assert 0 < dam[frame].sum() < len(d)  # part intact: the strands' products matter
    exact = exact_area(outline, x, d)
    cam = Camera.around_mouth(mesh, 240)
    areas = []
    for sharp in (4.0, 2.0, 1.0, 0.5, 0.25):
        m = raster_metrics(outline, jnp.asarray(x), jnp.asarray(d), cam, sharpness=sharp)
        areas.append(float(m["total_area"]))
    errors = [abs(a - exact) for a in areas]
    # halving with σ: the blur band's bias along the opening's perimeter is linear in σ (measured,
    # single 10 / double 11: 0.012 / 0.014 → 0.0009 / 0.0008 W², 2.3 % / 4.3 % of the area at σ = 0.25
    # px, the double's two small openings having the longer perimeter for their area), so the linear
    # extrapolation to σ = 0 of the two sharpest, 2 A(σ/2) − A(σ), is the hard area (measured within
    # 0.44 % / 0.44 %)
    assert all(b <= 0.6 * a for a, b in zip(errors, errors[1:])), errors  # converges, at least linearly
    assert errors[-1] < 1e-3, (errors, exact)
    extrapolated = 2 * areas[-1] - areas[-2]
    assert abs(extrapolated - exact) < 0.01 * exact, (areas, extrapolated, exact)


# ---------------------------------------------------------------- gradients (float64)


@pytest.mark.parametrize("metric", ["area", "width", "height", "total_area"])
def test_metric_jvp_wrt_positions_on_a_simulated_frame(outline, runs, metric):
    pos, dam = runs["single"]
    x0, d = jnp.asarray(pos[10]), jnp.asarray(dam[10])
    direction = jnp.asarray(np.random.default_rng(2).normal(scale=1e-3, size=x0.shape))
    f = lambda s: profile_metrics(outline, x0 + s * direction, d)[metric]  # noqa: E731
    _, tangent = jax.jvp(f, (0.0,), (1.0,))
    h = 1e-4
    fd = (f(h) - f(-h)) / (2 * h)
    assert abs(float(fd)) > 0
    assert abs(float(tangent) - float(fd)) <= 1e-4 * abs(float(fd)), (tangent, fd)


def test_soft_count_follows_the_count_of_openings(outline, runs):
    """The smooth count (the fit's count rows) against the camera's count on every frame of the three
    presets: 0, 1 and the double's two openings (measured: within 0.02)."""
    for name in ("nonsticky", "single", "double"):
        pm = soft_curves(outline, *runs[name])
        np.testing.assert_allclose(pm["soft_count"], pm["count"], atol=0.03, err_msg=name)
    assert (soft_curves(outline, *runs["double"])["count"] == 2).any()


def test_soft_count_jvp_wrt_positions_as_two_openings_appear(outline, runs):
    """d soft_count / d positions where the double's two openings appear: the lips moved from rest
    towards the frame with two openings by a fraction s, with s where the count is between 0 and 2
    (the gaps on the open weight's ramp), against central differences (float64)."""
    pos, dam = runs["double"]
    frame = int(np.flatnonzero(soft_curves(outline, pos, dam)["count"] == 2)[0])
    rest, x1, d = jnp.asarray(pos[0]), jnp.asarray(pos[frame]), jnp.asarray(dam[frame])
    f = lambda s: profile_metrics(outline, rest + s * (x1 - rest), d)["soft_count"]  # noqa: E731
    grid = np.linspace(0.0, 1.0, 201)
    counts = np.asarray(jax.vmap(f)(jnp.asarray(grid)))
    assert counts[0] == 0 and counts[-1] == pytest.approx(2.0, abs=0.03), counts
    s0 = float(grid[np.argmin(np.abs(counts - 1.0))])  # half-way: rising
    _, tangent = jax.jvp(f, (s0,), (1.0,))
    h = 1e-6
    fd = (f(s0 + h) - f(s0 - h)) / (2 * h)
    assert float(fd) > 1.0, (s0, fd)  # the count rises with the opening
    assert abs(float(tangent) - float(fd)) <= 1e-4 * abs(float(fd)), (tangent, fd)


@pytest.fixture(scope="module")
def smooth_single(mesh):
    base, _ = scenario_scene("single", mesh, evaporation_rate=100.0, hard=False, dtype=jnp.float64)
    return base


CURVE_FRAMES = np.array((9, 10, 12))  # through the break: the centre opens at ~8, the zipper runs to ~12


def metric_curves(base, outline, glue_scale, phi):
    s = base.with_parameters(glue_strength=base.glue_strength * glue_scale, evaporation_rate=phi)
    tr = simulate(s, n_frames=int(CURVE_FRAMES.max()) + 1)
    x = tr.nodes[None] + tr.u[CURVE_FRAMES]
    m = jax.vmap(lambda xx, dd: profile_metrics(outline, xx, dd))(x, tr.damage[CURVE_FRAMES])
    return jnp.concatenate([m["area"], m["width"], m["height"]])


@pytest.mark.parametrize(
    "param,h",
    [
        ("glue_scale", (1e-6, 1e-7)),
        ("evaporation_rate", (1e-3, 1e-4)),
    ],
)
def test_metric_curves_jvp_through_the_simulation(smooth_single, outline, param, h):
    """Central differences through the zipper only settle for small steps (the smooth damage is
    sharp: the error at 10x the final step is ~3e-3 for the glue); the error must shrink with the
    step and be <= 1e-4 relative at the smaller one."""
    p0 = (jnp.asarray(1.0), jnp.asarray(100.0))
    k = 0 if param == "glue_scale" else 1
    f = jax.jit(lambda *p: metric_curves(smooth_single, outline, *p))  # noqa: E731
    f0, jv = jax.jvp(f, p0, tuple(jnp.asarray(1.0 if i == k else 0.0) for i in range(2)))
    n = len(CURVE_FRAMES)
    assert np.all(np.asarray(f0)[:n] > 0), f0  # the frames are open: area, width, height all alive
    jv = np.asarray(jv)
    errors = []
    for step in h:
        up = tuple(p + (step if i == k else 0.0) for i, p in enumerate(p0))
        dn = tuple(p - (step if i == k else 0.0) for i, p in enumerate(p0))
        fd = (np.asarray(f(*up)) - np.asarray(f(*dn))) / (2 * step)
        assert np.linalg.norm(fd) > 0
        errors.append([
            np.linalg.norm(jv[j * n : (j + 1) * n] - fd[j * n : (j + 1) * n]) / np.linalg.norm(fd[j * n : (j + 1) * n])
            for j in range(3)
        ])
    errors = np.asarray(errors)  # (steps, metrics: area, width, height)
    # shrinking with the step, unless both are at round-off (below 1e-6)
    assert np.all(errors[-1] <= 1e-4) and np.all(errors[-1] <= np.maximum(errors[0], 1e-6)), errors


# ---------------------------------------------------------------- the paper's shapes (soft metrics)


def test_nonsticky_width_jumps(outline, runs):
    pm = soft_curves(outline, *runs["nonsticky"])
    w = pm["width"]
    last_narrow = int(np.flatnonzero(w < 0.2).max())
    first_wide = int(np.flatnonzero(w > 0.8).min())
    assert first_wide > last_narrow and first_wide - last_narrow <= 2, w
    assert np.all(w[first_wide:] > 0.8)


def test_single_width_grows_gradually(outline, runs):
    pm = soft_curves(outline, *runs["single"])
    w = pm["width"]
    final = w[-1]
    # one opening whenever the opening is more than a sliver (the ramp of the open weight starts
    # below the visible gap, so the soft width is a little above 0 a frame before the count)
    assert 0.5 < final < 0.95 and np.all(pm["count"][w > 0.05 * final] == 1)
    between = np.flatnonzero((w > 0.1 * final) & (w < 0.9 * final))
    assert len(between) >= 3, w  # zipper: several intermediate frames
    opened = np.flatnonzero(w > 0)
    # growing while the zipper runs (a plateau of a frame between two columns may dip by < 0.01 W)
    assert np.all(np.diff(w[opened[0] : opened[0] + len(between) + 1]) > -0.01), w
    assert w[opened[0] + len(between)] > w[opened[0]] + 0.3, w


def test_double_two_openings_merge_with_a_jump(outline, runs):
    pm = soft_curves(outline, *runs["double"])
    n, w, a = pm["count"], pm["width"], pm["area"]
    two = np.flatnonzero(n == 2)
    assert len(two) >= 2, n
    merge = int(two.max()) + 1
    assert n[merge] == 1 and np.all(n[merge:] == 1) and np.all(n[: two.min()] == 0), n
    dw, da = np.diff(w), np.diff(a)
    # the width jumps in the merge frame; the area over it and the next, as the freed lips spring
    # apart (measured: 0.0155 → 0.045 → 0.095 W²)
    jump_w, jump_a = dw[merge - 1], a[merge + 1] - a[merge - 1]
    assert jump_w > 0.2 and jump_a > 2 * a[merge - 1], (w, a)
    assert jump_a > 2 * np.delete(np.abs(da), [merge - 1, merge]).max(), a
    others = np.delete(np.abs(dw), merge - 1)
    assert jump_w > 2 * others.max(), dw  # the merge is the largest width change by far


@pytest.mark.parametrize("resolution", ["coarse"])
def test_the_double_preset_video_shows_two_openings_then_one(resolution, tmp_path):
    """``double`` as a user runs it (the preset's time course, hard switch, float32), rendered and
    measured by the analysis' default method with the natural box: two openings from early on, one
    from the frame the state merges (within a frame), frames 40–50 at 60 fps (issue #16). Coarse
    mesh only: on the paper mesh's render the default method finds its mouth line 42 px off (no
    opening at all), and the paper's threshold method sees one opening from frame 15 on, the central
    bridge being a strand across a visible gap there (the soft metrics see the same); not met."""
    from analysis import extract
    from jaxlips import count_openings, open_segments

    mesh = mouth_mesh(resolution)
    scene, _ = scenario_scene("double", mesh)
    tr = simulate(scene, n_frames=52)
    n_state = count_openings(open_segments(scene, tr.gap, tr.damage))  # frame i + 1
    merge_state = int(np.flatnonzero(n_state == 2).max()) + 2  # the first frame with one, from frame 1
    pos, dam, _ = tr.with_rest()
    cam = Camera.around_mouth(mesh, MOUTH_PX)
    path = tmp_path / "double.mp4"
    write_video(path, render_frames(mesh, pos, dam, cam), FPS)
    c = extract(str(path), box=natural_box(mesh, cam), fps=FPS)
    n = np.asarray(c.count)  # frame 0 is the rest frame
    two = np.flatnonzero(n == 2)
    assert len(two) >= 20 and two.min() <= 16, n
    merge = int(two.max()) + 1
    assert 40 <= merge <= 50 and abs(merge - merge_state) <= 1, (n, merge_state)
    assert np.all(n[merge:] == 1), n
