"""The procedural mouth mesh (jaxlips.lips.mesh) and its exporters (jaxlips.io.export)."""

from __future__ import annotations

import meshio
import numpy as np
import pytest

from jaxlips import LipMesh, critical_time_step, mouth_mesh, read_niftysim, simulate_model
from jaxlips.fem.hexahedra import hex_geometry
from jaxlips.io.export import DispConstraint, mouth_to_niftysim, write_niftysim, write_obj, write_vtu
from jaxlips.lips.mesh import (
    LOWER_LIP,
    RESOLUTIONS,
    SALIVA,
    SKIN,
    TISSUE,
    UPPER_LIP,
    Resolution,
    boundary_faces,
)

LEVELS = ("coarse", "medium", "paper")


@pytest.fixture(scope="module")
def meshes() -> dict[str, LipMesh]:
    return {level: mouth_mesh(level) for level in LEVELS}


@pytest.fixture(scope="module")
def coarse(meshes) -> LipMesh:
    return meshes["coarse"]


# ---------------------------------------------------------------------------------------------- size


def test_element_counts(meshes):
    assert abs(meshes["paper"].num_elements - 3414) <= 0.10 * 3414
    assert 150 <= meshes["coarse"].num_elements <= 500
    assert meshes["coarse"].num_elements < meshes["medium"].num_elements < meshes["paper"].num_elements


def test_explicit_counts():
    m = mouth_mesh((20, 9, 2))
    nx, ny, nz = m.grid_shape
    assert (nx, ny, nz) == (20, 9, 2)
    void = (len(m.upper_contour) - 1) - len(np.unique(m.saliva_column))
    assert m.num_elements == nx * ny * nz - void * nz
    m2 = mouth_mesh(Resolution(mouth_columns=16, side_columns=2, half_rows=3, layers=1, growth=1.0))
    assert m2.grid_shape == (20, 7, 1)
    np.testing.assert_allclose(np.diff(m2.y_lines[m2.slit_row + 1 :]), (0.02 - 1.5e-4) / 3)


# ---------------------------------------------------------------------------------------------- geometry


def _expected_volume(m: LipMesh, n: int = 4001) -> float:
    """Volume implied by the documented geometry, integrated independently of the grid: the slab,
    plus the lip bulge over the whole front, minus the unglued part of the slit row."""
    w, h, d, t = m.width, m.height, m.depth, m.saliva_thickness
    reach = m.mouth_width / 2 + m.lip_margin
    x = np.linspace(-w / 2, w / 2, n)
    g = np.where(np.abs(x) < reach, np.cos(np.pi / 2 * (x / reach) ** 2) ** 2, 0.0)
    s = np.linspace(0, m.lip_height, n)
    sp = 0.4 * m.lip_height
    f = np.where(
        s <= sp,
        1 - (1 - m.lip_roll) * np.sin(np.pi / 2 * (sp - s) / sp) ** 2,
        np.cos(np.pi / 2 * (s - sp) / (m.lip_height - sp)) ** 2,
    )
    int_g, int_f = np.trapezoid(g, x), np.trapezoid(f, s)
    front_slit = d + m.lip_bulge * g * m.lip_roll  # z of the front at the slit row, per x
    void = np.zeros_like(x, bool)
    n_m = len(m.upper_contour) - 1
    dx = m.mouth_width / n_m
    n_void = n_m - len(np.unique(m.saliva_column))
    edge = m.mouth_width / 2 - n_void / 2 * dx
    void = (np.abs(x) > edge) & (np.abs(x) < m.mouth_width / 2)
    slab = w * h * d
    bulge = 2 * m.lip_bulge * int_g * int_f + t * np.trapezoid(front_slit - d, x)
    return slab + bulge - t * np.trapezoid(np.where(void, front_slit, 0.0), x)


@pytest.mark.parametrize("level,tol", [("coarse", 0.01), ("medium", 0.002), ("paper", 0.001)])
def test_elements_valid_and_volume(meshes, level, tol):
    m = meshes[level]
    geom = hex_geometry(m.nodes, m.elements)  # raises MeshError on an inverted element
    assert np.all(geom.volume > 0)
    total = geom.volume.sum()
    expected = _expected_volume(m)
    assert abs(total - expected) < tol * expected, (total, expected)
    # the lips matter: the flat slab alone is off by more than the tolerance
    assert abs(total - m.width * m.height * m.depth) > 2 * tol * expected
    assert np.all(np.bincount(m.elements.ravel(), minlength=m.num_nodes) > 0), "orphan nodes"


def test_extent_and_axes(coarse):
    lo, hi = coarse.nodes.min(0), coarse.nodes.max(0)
    np.testing.assert_allclose(lo, [-0.03, -0.02, 0.0], atol=1e-15)
    np.testing.assert_allclose(hi[:2], [0.03, 0.02], atol=1e-15)
    assert 0.012 + 0.5 * coarse.lip_bulge < hi[2] <= 0.012 + coarse.lip_bulge + 1e-12
    front = coarse.nodes[coarse.upper_contour]
    mid = front[len(front) // 2]
    assert mid[2] > coarse.depth  # lips bulge forward at the mouth line
    np.testing.assert_allclose(coarse.mouth_width, 0.05, rtol=1e-12)
    np.testing.assert_allclose(coarse.corners[:, 0], [-0.025, 0.025], rtol=1e-12)
    np.testing.assert_allclose(coarse.corners[:, 1], 0.0, atol=1e-15)


def test_grid_finer_toward_mouth_line(meshes):
    m = meshes["paper"]
    rows = np.diff(m.y_lines[m.slit_row + 1 :])
    assert np.all(np.diff(rows) > 0)
    assert rows[-1] > 2 * rows[0]
    cols = np.diff(m.x_lines[m.corner_columns[0] : m.corner_columns[1] + 1])
    np.testing.assert_allclose(cols, cols[0], rtol=1e-9)


# ---------------------------------------------------------------------------------------------- saliva


@pytest.mark.parametrize("level", LEVELS)
def test_saliva_layer(meshes, level):
    m = meshes[level]
    s = m.saliva_elements
    assert np.all(m.region[s] == SALIVA) and np.sum(m.region == SALIVA) == len(s)
    assert np.all(m.body[s] == SALIVA)
    y = m.nodes[m.elements[s], 1]  # (S, 8)
    np.testing.assert_allclose(y[:, [0, 1, 4, 5]], -m.saliva_thickness / 2, atol=1e-15)
    np.testing.assert_allclose(y[:, [2, 3, 6, 7]], +m.saliva_thickness / 2, atol=1e-15)
    np.testing.assert_allclose(y.max(1) - y.min(1), m.saliva_thickness, rtol=1e-12)
    # one element thick: no two saliva elements are stacked in y
    upper_faces = {tuple(sorted(r)) for r in m.elements[s][:, [2, 3, 6, 7]]}
    lower_faces = {tuple(sorted(r)) for r in m.elements[s][:, [0, 1, 4, 5]]}
    assert not upper_faces & lower_faces
    # coverage of the mouth width, centred
    x = m.nodes[m.elements[s], 0]
    covered = x.max() - x.min()
    dx = m.mouth_width / (len(m.upper_contour) - 1)
    assert abs(covered - m.saliva_fraction * m.mouth_width) <= dx + 1e-12
    assert abs(x.max() + x.min()) < 1e-12
    assert covered < m.mouth_width - dx / 2  # unglued columns at the corners
    # normals and positions
    np.testing.assert_allclose(np.linalg.norm(m.saliva_normal, axis=1), 1.0, rtol=1e-12)
    assert np.all(m.saliva_normal[:, 1] > 0.99)
    p = m.saliva_position
    assert np.all((p >= -1) & (p <= 1)) and np.all(np.diff(p) >= 0) and p[-1] > p[0]
    np.testing.assert_allclose(p, x.mean(1) / (m.mouth_width / 2), rtol=1e-12)
    np.testing.assert_allclose(p, -p[::-1], atol=1e-12)
    nx, ny, nz = m.grid_shape
    assert len(s) == len(np.unique(m.saliva_column)) * nz


def test_saliva_time_step_stable_at_every_level(meshes):
    for level, m in meshes.items():
        s = m.saliva_elements
        dt_sal, _ = critical_time_step(m.nodes, m.elements[s], 7700.0, 191000.0, 1050.0)
        dt_tis, _ = critical_time_step(m.nodes, m.elements[m.tissue_elements], 800.0, 7000.0, 1050.0)
        assert dt_sal > 1e-5, level
        assert dt_tis > 1e-5, level


def test_void_near_corners_and_tissue_beyond(coarse):
    m = coarse
    nx, ny, nz = m.grid_shape
    i_l, i_r = m.corner_columns
    slit_elements = np.flatnonzero(np.isclose(m.nodes[m.elements, 1].mean(1), 0.0, atol=1e-12))
    xc = m.nodes[m.elements[slit_elements], 0].mean(1)
    outside = np.abs(xc) > m.mouth_width / 2
    assert np.all(m.region[slit_elements[outside]] == TISSUE)
    assert np.all(m.region[slit_elements[~outside]] == SALIVA)
    n_cols = len(np.unique(np.round(xc, 9)))
    assert n_cols == 2 * (i_l) + len(np.unique(m.saliva_column)) < nx  # void columns have no element


# ---------------------------------------------------------------------------------------------- lips


def _components(elements: np.ndarray) -> int:
    """Number of groups of elements connected through shared nodes (union-find over nodes)."""
    parent = {int(n): int(n) for n in np.unique(elements)}

    def find(a):
        while parent[a] != a:
            parent[a] = parent[parent[a]]
            a = parent[a]
        return a

    for row in elements:
        r0 = find(int(row[0]))
        for n in row[1:]:
            parent[find(int(n))] = r0
    return len({find(int(n)) for n in np.unique(elements)})


@pytest.mark.parametrize("level", LEVELS)
def test_lips_are_separate_bodies(meshes, level):
    m = meshes[level]
    t = m.tissue_elements
    centre = m.nodes[m.elements[t]].mean(1)
    inside = np.abs(centre[:, 0]) < m.mouth_width / 2
    above = set(m.elements[t[inside & (centre[:, 1] > 0)]].ravel())
    below = set(m.elements[t[inside & (centre[:, 1] < 0)]].ravel())
    assert not above & below
    # no tissue element inside the mouth bridges the slit: all its nodes lie on one side
    y = m.nodes[m.elements[t[inside]], 1]
    half = m.saliva_thickness / 2
    assert np.all((y.min(1) >= half - 1e-15) | (y.max(1) <= -half + 1e-15))
    # so the upper and lower lip tissue are joined only through saliva and beyond the corners:
    # the tissue inside the mouth splits into exactly two node-connected parts
    assert _components(m.elements[t[inside]]) == 2
    assert _components(m.elements[t]) == 1  # joined beyond the corners
    assert _components(np.concatenate([m.elements[t[inside]], m.elements[m.saliva_elements]])) == 1
    up = set(m.elements[m.body == UPPER_LIP].ravel())
    lo = set(m.elements[m.body == LOWER_LIP].ravel())
    assert up and lo and not up & lo
    # the saliva joins them: each saliva element touches both lips
    for e in m.saliva_elements[:: max(1, len(m.saliva_elements) // 5)]:
        nodes = set(m.elements[e])
        assert nodes & above and nodes & below
    # lip bodies are tissue near the slit, inside the mouth (plus margin)
    lip = np.isin(m.body, [UPPER_LIP, LOWER_LIP])
    c_all = m.nodes[m.elements].mean(1)
    assert np.all(m.region[lip] == TISSUE)
    assert np.all(np.abs(c_all[lip, 0]) < m.mouth_width / 2 + m.lip_margin)
    assert np.all(np.abs(c_all[lip, 1]) < m.saliva_thickness / 2 + m.lip_height)
    assert np.all(c_all[m.body == UPPER_LIP, 1] > 0) and np.all(c_all[m.body == LOWER_LIP, 1] < 0)


@pytest.mark.parametrize("level", LEVELS)
def test_contours(meshes, level):
    m = meshes[level]
    up, lo = m.nodes[m.upper_contour], m.nodes[m.lower_contour]
    assert len(up) == len(lo) >= 5
    assert len(set(m.upper_contour) | set(m.lower_contour)) == 2 * len(up)
    np.testing.assert_allclose(up[:, 0], lo[:, 0], atol=0)
    assert np.all(np.diff(up[:, 0]) > 0)
    np.testing.assert_allclose(up[[0, -1], 0], [-m.mouth_width / 2, m.mouth_width / 2], rtol=1e-12)
    np.testing.assert_allclose(up[:, 1] - lo[:, 1], m.saliva_thickness, rtol=1e-12)
    np.testing.assert_allclose(m.rest_gap, m.saliva_thickness, rtol=1e-12)
    # front edge: the largest z of the node column at that (x, y)
    for ids in (m.upper_contour, m.lower_contour):
        for node in ids[:: max(1, len(ids) // 4)]:
            same = np.all(np.isclose(m.nodes[:, :2], m.nodes[node, :2], atol=1e-12), axis=1)
            assert m.nodes[node, 2] == m.nodes[same, 2].max()
    # the contours bound the saliva segments
    x_sal = m.nodes[m.elements[m.saliva_elements], 0].mean(1)
    assert np.all((up[m.saliva_column, 0] < x_sal) & (x_sal < up[m.saliva_column + 1, 0]))
    np.testing.assert_allclose(m.corners, 0.5 * (up[[0, -1]] + lo[[0, -1]]))


# ---------------------------------------------------------------------------------------------- boundary


@pytest.mark.parametrize("level", LEVELS)
def test_fixed_nodes(meshes, level):
    m = meshes[level]
    p = m.nodes[m.fixed_nodes]
    on_back = np.isclose(p[:, 2], 0.0, atol=1e-15)
    on_border = np.isclose(np.abs(p[:, 0]), m.width / 2, rtol=1e-12) | np.isclose(
        np.abs(p[:, 1]), m.height / 2, rtol=1e-12
    )
    assert np.all(on_back | on_border)
    # ... and every such node is fixed
    q = m.nodes
    should = np.isclose(q[:, 2], 0, atol=1e-15) | np.isclose(np.abs(q[:, 0]), m.width / 2, rtol=1e-12)
    should |= np.isclose(np.abs(q[:, 1]), m.height / 2, rtol=1e-12)
    np.testing.assert_array_equal(np.flatnonzero(should), m.fixed_nodes)
    np.testing.assert_array_equal(np.union1d(m.posterior_nodes, m.border_nodes), m.fixed_nodes)
    assert not np.isin(m.upper_contour[1:-1], m.fixed_nodes).any()


@pytest.mark.parametrize("level", LEVELS)
def test_front_faces(meshes, level):
    m = meshes[level]
    f = m.front_faces
    p = m.nodes[f]
    normal = np.cross(p[:, 2] - p[:, 0], p[:, 3] - p[:, 1])
    assert np.all(normal[:, 2] > 0)  # counter-clockwise seen from +z = outward toward the camera
    # outward: the element's centre lies behind its front face
    centre = m.nodes[m.elements[m.front_face_element]].mean(1)
    assert np.all(np.einsum("qk,qk->q", normal, p.mean(1) - centre) > 0)
    assert set(np.unique(m.front_face_body)) == {SKIN, SALIVA, UPPER_LIP, LOWER_LIP}
    np.testing.assert_array_equal(m.front_face_body, m.body[m.front_face_element])
    # the front faces cover the frontal projection of the slab except the unglued slit cells
    xy = p[..., :2]
    d1, d2 = xy[:, 2] - xy[:, 0], xy[:, 3] - xy[:, 1]
    area = 0.5 * np.abs(d1[:, 0] * d2[:, 1] - d1[:, 1] * d2[:, 0]).sum()
    n_m = len(m.upper_contour) - 1
    void = (n_m - len(np.unique(m.saliva_column))) * m.mouth_width / n_m * m.saliva_thickness
    np.testing.assert_allclose(area, m.width * m.height - void, rtol=1e-12)
    # exactly one front face per (column, row) that has elements: bin each face's and each element's
    # centre into the grid's x and y lines; the faces' cells are all distinct and are exactly the cells
    # holding an element, and each face belongs to the front-most element (largest layer) of its cell
    def cell(xy):
        i = np.searchsorted(m.x_lines, xy[:, 0]) - 1
        j = np.searchsorted(m.y_lines, xy[:, 1]) - 1
        return i * len(m.y_lines) + j

    nx, ny, nz = m.grid_shape
    face_cell = cell(xy.mean(1))
    element_centre = m.nodes[m.elements].mean(1)
    element_cell = cell(element_centre[:, :2])
    assert len(np.unique(face_cell)) == len(f)  # no (column, row) has two front faces
    np.testing.assert_array_equal(np.sort(face_cell), np.unique(element_cell))  # and none has none
    n_m = len(m.upper_contour) - 1
    assert len(f) == nx * ny - (n_m - len(np.unique(m.saliva_column)))  # the void slit cells have none
    frontmost = {}
    for e, c in enumerate(element_cell):
        if c not in frontmost or element_centre[e, 2] > element_centre[frontmost[c], 2]:
            frontmost[c] = e
    np.testing.assert_array_equal(m.front_face_element, [frontmost[c] for c in face_cell])
    # each front face is a boundary face of its element (the +z face, nodes 4-7)
    all_faces, owner = boundary_faces(m.elements)
    boundary = {tuple(sorted(q)) for q in all_faces}
    assert all(tuple(sorted(q)) in boundary for q in f)
    assert np.all(np.sort(f, 1) == np.sort(m.elements[m.front_face_element][:, 4:], 1))


def test_immutable(coarse):
    with pytest.raises(ValueError):
        coarse.nodes[0, 0] = 1.0
    with pytest.raises(AttributeError):
        coarse.nodes = coarse.nodes  # frozen dataclass
    # the counts the summary states, derived from the named resolution's grid: every cell, less the
    # unglued (void) cells of the slit row, one per unglued mouth column and layer
    res = RESOLUTIONS["coarse"]
    nx, ny, nz = res.grid_shape
    assert coarse.grid_shape == (nx, ny, nz)
    n_cols = len(np.unique(coarse.saliva_column))
    n_elements = nx * ny * nz - (res.mouth_columns - n_cols) * nz
    n_saliva = n_cols * nz
    assert coarse.num_elements == n_elements and len(coarse.saliva_elements) == n_saliva
    assert coarse.num_nodes == (nx + 1) * (ny + 1) * (nz + 1)
    text = coarse.summary()
    assert f"LipMesh: {n_elements} hexahedra ({n_elements - n_saliva} tissue, {n_saliva} saliva)" in text
    assert f"grid {nx} x {ny} x {nz} cells" in text and f"saliva: {n_cols} columns x {nz} layers" in text


def test_equality_and_hash_are_by_geometry(coarse):
    again = mouth_mesh("coarse")
    assert again is not coarse and again == coarse and hash(again) == hash(coarse)
    assert again.fingerprint() == coarse.fingerprint()
    assert len({coarse, again}) == 1  # usable as a dict key / static field: one entry for equal meshes
    medium = mouth_mesh("medium")
    assert medium != coarse and hash(medium) != hash(coarse)
    # the same grid with another geometry is another mesh too
    other = mouth_mesh("coarse", lip_bulge=coarse.lip_bulge * 0.5)
    assert other.grid_shape == coarse.grid_shape and other != coarse and hash(other) != hash(coarse)
    assert coarse != "coarse" and coarse != coarse.nodes


def test_lip_inner_nodes(coarse):
    up, lo = coarse.lip_inner_nodes()
    assert len(up) == len(lo) > 0
    np.testing.assert_allclose(coarse.nodes[up, 1], coarse.saliva_thickness / 2)
    np.testing.assert_allclose(coarse.nodes[lo, 1], -coarse.saliva_thickness / 2)
    assert not np.isin(np.concatenate([up, lo]), coarse.fixed_nodes).any()


# ---------------------------------------------------------------------------------------------- arguments


@pytest.mark.parametrize(
    "kwargs,match",
    [
        (dict(saliva_thickness=2e-4), r"at least 0\.3 mm.*1e-5 s.*0\.14 mm"),
        (dict(saliva_thickness=-1e-3), "saliva_thickness must be positive"),
        (dict(saliva_fraction=0.0), r"saliva_fraction must be in \(0, 1\]"),
        (dict(saliva_fraction=1.2), r"saliva_fraction must be in \(0, 1\]"),
        (dict(mouth_width=0.07), "must be smaller than the slab width"),
        (dict(lip_height=0.025), "lips do not fit"),
        (dict(lip_bulge=-0.001), "lip_bulge must be non-negative"),
        (dict(depth=float("nan")), "depth must be positive and finite"),
        (dict(lip_roll=2.0), r"lip_roll must be in \[0, 1\]"),
        (dict(resolution="ultra"), "unknown resolution 'ultra'.*'coarse', 'medium', 'paper'"),
        (dict(resolution=(20, 8, 2)), "ny must be odd"),
        (dict(resolution=(20, 9)), "three cell counts"),
        (dict(resolution=Resolution(3, 1, 4, 2)), "at least 4 columns"),
        (dict(resolution=Resolution(14, 0, 4, 2)), "side_columns must be >= 1"),
        (dict(resolution=Resolution(14, 1, 4, 2, growth=0.5)), "row growth must be"),
    ],
)
def test_bad_arguments(kwargs, match):
    resolution = kwargs.pop("resolution", "coarse")
    with pytest.raises(ValueError, match=match):
        mouth_mesh(resolution, **kwargs)


def test_thicker_saliva_and_full_fraction():
    m = mouth_mesh("coarse", saliva_thickness=5e-4, saliva_fraction=1.0)
    assert len(np.unique(m.saliva_column)) == len(m.upper_contour) - 1
    np.testing.assert_allclose(m.rest_gap, 5e-4)
    hex_geometry(m.nodes, m.elements)
    assert mouth_mesh("coarse", saliva_thickness=3e-4).saliva_thickness == 3e-4  # the limit itself is fine


# ---------------------------------------------------------------------------------------------- export


def test_write_vtu_roundtrip(coarse, tmp_path):
    u = np.random.default_rng(0).normal(size=(coarse.num_nodes, 3))
    damage = np.linspace(0, 1, coarse.num_elements)
    path = write_vtu(coarse, tmp_path / "mouth.vtu", point_data={"u": u}, cell_data={"damage": damage})
    back = meshio.read(path)
    np.testing.assert_allclose(back.points, coarse.nodes)
    np.testing.assert_array_equal(back.cells_dict["hexahedron"], coarse.elements)
    np.testing.assert_array_equal(back.cell_data_dict["region"]["hexahedron"], coarse.region)
    np.testing.assert_array_equal(back.cell_data_dict["body"]["hexahedron"], coarse.body)
    np.testing.assert_allclose(back.cell_data_dict["damage"]["hexahedron"], damage)
    np.testing.assert_allclose(back.point_data["u"], u)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["mouth.vtu"]  # no temp file left
    with pytest.raises(ValueError, match="one per node"):
        write_vtu(coarse, tmp_path / "bad.vtu", point_data={"u": u[:-1]})


def test_write_obj_roundtrip(coarse, tmp_path):
    u = np.zeros((coarse.num_nodes, 3))
    u[:, 1] = 1e-3
    path = write_obj(coarse, tmp_path / "front.obj", displacement=u)
    back = meshio.read(path)
    quads = back.cells_dict["quad"]
    assert len(quads) == len(coarse.front_faces)
    used = np.unique(coarse.front_faces)
    assert len(back.points) == len(used)
    np.testing.assert_allclose(back.points, coarse.nodes[used] + u[used])
    np.testing.assert_allclose(back.points[quads], coarse.nodes[coarse.front_faces] + [0, 1e-3, 0])
    tri = meshio.read(write_obj(coarse, tmp_path / "all.obj", surface="boundary", triangles=True))
    assert len(tri.cells_dict["triangle"]) == 2 * len(boundary_faces(coarse.elements)[0])
    assert len(tri.points) == len(np.unique(boundary_faces(coarse.elements)[0])) < coarse.num_nodes


def test_niftysim_tissue_only_roundtrip_and_run(coarse, tmp_path):
    path = tmp_path / "mouth.xml"
    new_id = mouth_to_niftysim(coarse, path, total_time=2e-4, pull_open=1e-3)
    np.testing.assert_array_equal(new_id, np.arange(coarse.num_nodes))
    model = read_niftysim(path)
    tissue = coarse.tissue_elements
    np.testing.assert_array_equal(model.nodes, coarse.nodes)
    np.testing.assert_array_equal(model.elements, coarse.elements[tissue])
    np.testing.assert_array_equal(model.mu, 800.0)
    np.testing.assert_array_equal(model.bulk, 7000.0)
    np.testing.assert_array_equal(model.density, 1050.0)
    assert (model.dt, model.total_time, model.damping, model.hg_kappa) == (1e-5, 2e-4, 80.0, 0.075)
    pres = np.asarray(model.bcs.prescribed)
    up, lo = coarse.lip_inner_nodes()
    np.testing.assert_array_equal(np.flatnonzero(pres.all(0)), coarse.fixed_nodes)  # Fix DOF="all"
    np.testing.assert_array_equal(np.flatnonzero(pres.any(0)), np.union1d(coarse.fixed_nodes, np.r_[up, lo]))
    np.testing.assert_array_equal(np.flatnonzero(pres[1] & ~pres[0]), np.sort(np.r_[up, lo]))  # Disp DOF 1
    disp = np.asarray(model.bcs.disp)
    assert disp.shape == (1, 3, coarse.num_nodes) and model.constraints == ["Fix", "Disp"]
    np.testing.assert_allclose(disp[0, 1, up], 5e-4)
    np.testing.assert_allclose(disp[0, 1, lo], -5e-4)
    traj = simulate_model(model.to_tled(), 20)
    u = np.asarray(traj.u_final)
    assert np.all(np.isfinite(u))
    np.testing.assert_array_equal(u[coarse.fixed_nodes], 0.0)
    assert np.all(u[up, 1] > 0) and np.all(u[lo, 1] < 0)  # prescribed: POLY345 amplitude 1 at 20 steps
    # the free tissue next to the pulled faces follows (upper lip up, lower lip down)
    nx, ny, nz = coarse.grid_shape
    mid = (coarse.corner_columns[0] + coarse.corner_columns[1]) // 2
    above = coarse.node_id(mid, coarse.slit_row + 2, nz)
    below = coarse.node_id(mid, coarse.slit_row - 1, nz)
    assert u[above, 1] > 0 > u[below, 1]


def test_write_niftysim_materials_and_disp(tmp_path):
    m = mouth_mesh("coarse")
    mu = np.where(m.region == SALIVA, 7700.0, 800.0)
    bulk = np.where(m.region == SALIVA, 191000.0, 7000.0)
    tip = m.upper_contour[len(m.upper_contour) // 2]
    path = write_niftysim(
        tmp_path / "full.xml",
        m.nodes,
        m.elements,
        mu=mu,
        bulk=bulk,
        density=1050.0,
        fixed_nodes=m.fixed_nodes,
        dt=1e-5,
        total_time=0.01,
        damping=80.0,
        disp=[DispConstraint(np.array([tip]), "all", 1e-3, "RAMP"), (np.array([tip, tip + 1]), 2, [1e-4, 2e-4])],
    )
    model = read_niftysim(path)
    np.testing.assert_array_equal(model.mu, mu)
    np.testing.assert_array_equal(model.bulk, bulk)
    assert model.constraints == ["Fix", "Disp", "Disp"]
    assert model.bcs.disp_shapes[0] != model.bcs.disp_shapes[1]
    np.testing.assert_allclose(np.asarray(model.bcs.disp)[0, :, tip], 1e-3)
    np.testing.assert_allclose(np.asarray(model.bcs.disp)[1, 2, [tip, tip + 1]], [1e-4, 2e-4])
    with pytest.raises(ValueError, match="dof must be 0, 1, 2 or 'all'"):
        write_niftysim(
            tmp_path / "bad.xml", m.nodes, m.elements, mu=800, bulk=7000, density=1050,
            fixed_nodes=m.fixed_nodes, dt=1e-5, total_time=0.01, damping=80, disp=([tip], 3, 1e-3),
        )
    assert not (tmp_path / "bad.xml").exists()
    with pytest.raises(ValueError, match="unknown LoadShape"):
        write_niftysim(
            tmp_path / "bad.xml", m.nodes, m.elements, mu=800, bulk=7000, density=1050,
            fixed_nodes=m.fixed_nodes, dt=1e-5, total_time=0.01, damping=80, disp=([tip], 1, 1e-3, "WOBBLE"),
        )
    assert sorted(p.name for p in tmp_path.iterdir()) == ["full.xml"]
    assert path.read_text().count("<ElementSet") == 2
