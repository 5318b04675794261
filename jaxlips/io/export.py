"""Writing meshes for viewers (VTU for ParaView, OBJ for Blender) and models for NiftySim.

Every writer is atomic: it writes a temporary file in the destination folder and renames it over the
destination (``os.replace``), so a reader never sees a half-written file.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import meshio
import numpy as np

from jaxlips.io.atomic import atomic_path
from jaxlips.lips.constants import TISSUE_MATERIAL

from jaxlips.fem.loads import LoadShape
from jaxlips.lips.mesh import TISSUE, LipMesh, boundary_faces

__all__ = [
    "DispConstraint",
    "write_vtu",
    "write_obj",
    "write_niftysim",
    "mouth_to_niftysim",
    "TISSUE_MU",
    "TISSUE_BULK",
    "TISSUE_DENSITY",
]

#: Soft tissue of the paper's Table 1: neo-Hookean μ (Pa), K (Pa), ρ (kg/m³).
TISSUE_MU, TISSUE_BULK, TISSUE_DENSITY = TISSUE_MATERIAL.mu, TISSUE_MATERIAL.bulk, TISSUE_MATERIAL.density


def _atomic(path: str | os.PathLike, write: Callable[[Path], None]) -> Path:
    """Call ``write(tmp)`` on a temporary path beside ``path`` (same suffix), renamed at the end
    (:func:`jaxlips.io.atomic.atomic_path`)."""
    with atomic_path(path) as tmp:
        write(tmp)
    return Path(path)


def _per(arr, n: int, what: str, name: str) -> np.ndarray:
    arr = np.asarray(arr)
    if arr.shape[:1] != (n,):
        raise ValueError(f"{what} {name!r} must have {n} rows (one per {what.split()[0]}), got shape {arr.shape}")
    return arr


# ----------------------------------------------------------------------------------------------
# Viewers


def write_vtu(
    mesh: LipMesh,
    path: str | os.PathLike,
    point_data: Mapping[str, np.ndarray] | None = None,
    cell_data: Mapping[str, np.ndarray] | None = None,
) -> Path:
    """Write the volume mesh as VTK XML unstructured grid (hexahedra).

    Cell data always holds ``region`` (0 tissue, 1 saliva) and ``body`` (0 skin, 1 saliva, 2 upper
    lip, 3 lower lip); point data holds ``fixed`` (1 on the fixed nodes).

    Args:
        mesh: the mesh.
        path: destination ``.vtu``.
        point_data: name → (N,) or (N, k) array per node (e.g. ``{"u": displacement}``).
        cell_data: name → (E,) or (E, k) array per element (e.g. ``{"damage": d}``).
    """
    n, e = mesh.num_nodes, mesh.num_elements
    fixed = np.zeros(n, np.uint8)
    fixed[mesh.fixed_nodes] = 1
    pdata = {"fixed": fixed}
    for name, value in (point_data or {}).items():
        pdata[name] = _per(value, n, "node data", name)
    cdata = {"region": [np.asarray(mesh.region, np.int32)], "body": [np.asarray(mesh.body, np.int32)]}
    for name, value in (cell_data or {}).items():
        cdata[name] = [_per(value, e, "element data", name)]
    out = meshio.Mesh(
        np.asarray(mesh.nodes, np.float64), [("hexahedron", np.asarray(mesh.elements))], point_data=pdata, cell_data=cdata
    )
    return _atomic(path, lambda tmp: meshio.write(tmp, out, file_format="vtu"))


def write_obj(
    mesh: LipMesh,
    path: str | os.PathLike,
    displacement: np.ndarray | None = None,
    *,
    surface: str = "front",
    triangles: bool = False,
) -> Path:
    """Write a surface of the mesh as Wavefront OBJ (importable by Blender).

    Only the vertices the surface uses are written, renumbered in ascending node order.

    Args:
        mesh: the mesh.
        path: destination ``.obj``.
        displacement: optional (N, 3) displacement (m) added to the reference nodes.
        surface: ``"front"`` (the quads facing the camera, ``mesh.front_faces``) or ``"boundary"``
            (every boundary quad, outward).
        triangles: split each quad into two triangles (a b c, a c d) instead of writing quads.
    """
    nodes = np.asarray(mesh.nodes, np.float64)
    if displacement is not None:
        displacement = np.asarray(displacement, np.float64)
        if displacement.shape != nodes.shape:
            raise ValueError(f"displacement must have shape {nodes.shape}, got {displacement.shape}")
        nodes = nodes + displacement
    if surface == "front":
        faces = np.asarray(mesh.front_faces)
    elif surface == "boundary":
        faces = boundary_faces(mesh.elements)[0]
    else:
        raise ValueError(f"surface must be 'front' or 'boundary', got {surface!r}")
    used, local = np.unique(faces, return_inverse=True)
    local = local.reshape(faces.shape)
    if triangles:
        cells = [("triangle", np.concatenate([local[:, [0, 1, 2]], local[:, [0, 2, 3]]]))]
    else:
        cells = [("quad", local)]
    out = meshio.Mesh(nodes[used], cells)
    return _atomic(path, lambda tmp: meshio.write(tmp, out, file_format="obj"))


# ----------------------------------------------------------------------------------------------
# NiftySim


@dataclass(frozen=True)
class DispConstraint:
    """A NiftySim ``Disp`` constraint.

    Attributes:
        nodes: (n,) node ids (0-based).
        dof: 0, 1, 2 or ``"all"``.
        magnitude: displacement (m) at load amplitude 1: a scalar (``UNIFORM``) or (n,) per node
            (``DIFFORM``).
        load_shape: NiftySim load shape name (POLY345, RAMP, STEP, HILLY, RAMPHOLD).
    """

    nodes: np.ndarray
    dof: int | str
    magnitude: float | np.ndarray
    load_shape: str = "POLY345"


def _fmt(values) -> str:
    return " ".join(repr(float(v)) for v in np.asarray(values).ravel())


def _id_lines(ids: np.ndarray, indent: str, per_line: int = 16) -> str:
    ids = np.asarray(ids).ravel()
    return "\n".join(
        indent + " ".join(str(int(v)) for v in ids[i : i + per_line]) for i in range(0, len(ids), per_line)
    )


def _as_disp_list(disp) -> list[DispConstraint]:
    if disp is None:
        return []
    if isinstance(disp, DispConstraint):
        return [disp]
    if isinstance(disp, tuple) and len(disp) in (3, 4) and not isinstance(disp[0], (DispConstraint, tuple)):
        return [DispConstraint(*disp)]
    out = []
    for d in disp:
        out.extend(_as_disp_list(d))
    return out


def write_niftysim(
    path: str | os.PathLike,
    nodes: np.ndarray,
    elements: np.ndarray,
    *,
    mu,
    bulk,
    density,
    fixed_nodes: np.ndarray,
    dt: float,
    total_time: float,
    damping: float,
    hg_kappa: float = 0.075,
    disp: DispConstraint | Sequence[DispConstraint] | tuple | None = None,
    comment: str | None = None,
) -> Path:
    """Write a NiftySim XML model of H8 neo-Hookean elements (0-based ids).

    One ``<ElementSet>`` per distinct (μ, K, ρ) triple, each ``<Material Type="NH">`` with its
    ``<ElasticParams>`` and ``<Density>``; one ``<Constraint Type="Fix" DOF="all">`` for the fixed
    nodes; one ``<Constraint Type="Disp">`` per entry of ``disp``; ``<SystemParams>`` with TimeStep,
    TotalTime, DampingCoeff, HGKappa and Density (the first element's, as NiftySim's default).

    Args:
        path: destination ``.xml``.
        nodes: (N, 3) coordinates (m). elements: (E, 8) node ids, VTK_HEXAHEDRON order.
        mu, bulk, density: scalars or (E,) per element (Pa, Pa, kg/m³).
        fixed_nodes: ids whose three DOFs are fixed.
        dt, total_time: time step and total time (s). damping: mass-proportional α (1/s).
        hg_kappa: hourglass coefficient κ.
        disp: a :class:`DispConstraint`, a tuple (nodes, dof, magnitude[, load_shape]), or a list of them.
        comment: an XML comment placed first in ``<Model>``.

    Raises:
        ValueError: inconsistent shapes, non-positive parameters, out-of-range ids, a bad DOF or load shape.
    """
    nodes = np.asarray(nodes, np.float64)
    elements = np.asarray(elements)
    if nodes.ndim != 2 or nodes.shape[1] != 3:
        raise ValueError(f"nodes must have shape (N, 3), got {nodes.shape}")
    if elements.ndim != 2 or elements.shape[1] != 8:
        raise ValueError(f"elements must have shape (E, 8) (H8 hexahedra), got {elements.shape}")
    n, e = len(nodes), len(elements)
    if e == 0 or elements.min() < 0 or elements.max() >= n:
        raise ValueError(f"elements must be non-empty and refer to nodes 0..{n - 1}")
    mats = []
    for name, value in (("mu", mu), ("bulk", bulk), ("density", density)):
        arr = np.broadcast_to(np.asarray(value, np.float64), (e,))
        if not (np.all(np.isfinite(arr)) and np.all(arr > 0)):
            raise ValueError(f"{name} must be positive and finite")
        mats.append(arr)
    for name, value in (("dt", dt), ("total_time", total_time)):
        if not (np.isfinite(value) and value > 0):
            raise ValueError(f"{name} must be positive, got {value}")
    if not (np.isfinite(damping) and damping >= 0 and np.isfinite(hg_kappa) and hg_kappa >= 0):
        raise ValueError(f"damping and hg_kappa must be non-negative, got {damping}, {hg_kappa}")
    fixed_nodes = np.unique(np.asarray(fixed_nodes, np.int64))
    if fixed_nodes.size and (fixed_nodes[0] < 0 or fixed_nodes[-1] >= n):
        raise ValueError(f"fixed_nodes must be in 0..{n - 1}")

    table, inverse = np.unique(np.stack(mats, axis=1), axis=0, return_inverse=True)
    inverse = inverse.ravel()
    lines = ['<?xml version="1.0" encoding="utf-8"?>', "<Model>"]
    if comment:
        lines.append(f"   <!--{comment.replace('--', '- -')}-->")
    lines.append(f'   <Nodes DOF="3" NumNodes="{n}">')
    lines += [f"      {_fmt(p)}" for p in nodes]
    lines.append("   </Nodes>")
    lines.append(f'   <Elements NumEls="{e}" Type="H8">')
    lines += ["      " + " ".join(str(int(v)) for v in row) for row in elements]
    lines.append("   </Elements>")
    for s, (m, k, rho) in enumerate(table):
        ids = np.flatnonzero(inverse == s)
        lines += [
            f'   <ElementSet Size="{len(ids)}">',
            '      <Material Type="NH">',
            f"         <Density>{float(rho)!r}</Density>",
            '         <ElasticParams NumParams="2">',
            f"            {float(m)!r} {float(k)!r}",
            "         </ElasticParams>",
            "      </Material>",
            _id_lines(ids, "      "),
            "   </ElementSet>",
        ]
    if fixed_nodes.size:
        lines += [
            f'   <Constraint Type="Fix" DOF="all" NumNodes="{len(fixed_nodes)}">',
            "      <Nodes>",
            _id_lines(fixed_nodes, "         "),
            "      </Nodes>",
            "   </Constraint>",
        ]
    for c, d in enumerate(_as_disp_list(disp)):
        ids = np.asarray(d.nodes, np.int64).ravel()
        if ids.size == 0 or ids.min() < 0 or ids.max() >= n:
            raise ValueError(f"disp constraint {c}: node ids must be non-empty and in 0..{n - 1}")
        dof = str(d.dof).strip().lower()
        if dof not in ("0", "1", "2", "all"):
            raise ValueError(f"disp constraint {c}: dof must be 0, 1, 2 or 'all', got {d.dof!r}")
        shape = LoadShape.parse(str(d.load_shape)).name  # ValueError names the valid shapes
        mag = np.asarray(d.magnitude, np.float64)
        if not np.all(np.isfinite(mag)):
            raise ValueError(f"disp constraint {c}: magnitudes must be finite")
        if mag.ndim == 0:
            mtype, mtext = "UNIFORM", _fmt(mag)
        elif mag.shape == (ids.size,):
            mtype, mtext = "DIFFORM", _fmt(mag)
        else:
            raise ValueError(
                f"disp constraint {c}: magnitude must be a scalar or one value per node ({ids.size}), "
                f"got shape {mag.shape}"
            )
        lines += [
            f'   <Constraint Type="Disp" DOF="{dof}" NumNodes="{ids.size}" LoadShape="{shape}">',
            "      <Nodes>",
            _id_lines(ids, "         "),
            "      </Nodes>",
            f'      <Magnitudes Type="{mtype}">',
            f"         {mtext}",
            "      </Magnitudes>",
            "   </Constraint>",
        ]
    lines += [
        "   <SystemParams>",
        f"      <TimeStep>{float(dt)!r}</TimeStep>",
        f"      <TotalTime>{float(total_time)!r}</TotalTime>",
        f"      <DampingCoeff>{float(damping)!r}</DampingCoeff>",
        f"      <HGKappa>{float(hg_kappa)!r}</HGKappa>",
        f"      <Density>{float(mats[2][0])!r}</Density>",
        "   </SystemParams>",
        "</Model>",
        "",
    ]
    text = "\n".join(lines)

    def write(tmp: Path) -> None:
        tmp.write_text(text, encoding="utf-8")

    return _atomic(path, write)


def mouth_to_niftysim(
    mesh: LipMesh,
    path: str | os.PathLike,
    *,
    mu: float = TISSUE_MU,
    bulk: float = TISSUE_BULK,
    density: float = TISSUE_DENSITY,
    dt: float = 1e-5,
    total_time: float = 0.5,
    damping: float = 80.0,
    hg_kappa: float = 0.075,
    pull_open: float | None = None,
    load_shape: str = "POLY345",
    disp: DispConstraint | Sequence[DispConstraint] | tuple | None = None,
) -> np.ndarray:
    """Write the TISSUE-ONLY mouth (saliva elements dropped) as a NiftySim model.

    Defaults are the paper's Table 1: tissue μ = 800 Pa, K = 7000 Pa, ρ = 1050 kg/m³, Δt = 1e-5 s,
    damping 80 1/s, κ = 0.075; T = 0.5 s. ``mesh.fixed_nodes`` are fixed in all DOFs.

    Args:
        mesh: the mouth. path: destination ``.xml``.
        pull_open: if given (m), a ``Disp`` constraint in y (``load_shape``) moves the inner faces of
            the lips apart by this much in total: +pull_open/2 on the upper lip's inner face,
            −pull_open/2 on the lower lip's, at every node strictly between the corners except the
            posterior (fixed) ones (:meth:`LipMesh.lip_inner_nodes`).
        disp: further Disp constraints, node ids of ``mesh``.

    Returns:
        (N,) new id of each mesh node in the file, −1 for a node used only by saliva elements (none for
        meshes from :func:`~jaxlips.lips.mesh.mouth_mesh`, where the map is the identity).
    """
    keep = np.flatnonzero(np.asarray(mesh.region) == TISSUE)
    elements = np.asarray(mesh.elements)[keep]
    used = np.unique(elements)
    new_id = np.full(mesh.num_nodes, -1, np.int64)
    new_id[used] = np.arange(len(used))

    def remap(ids, what):
        ids = np.asarray(ids, np.int64)
        out = new_id[ids]
        if np.any(out < 0):
            raise ValueError(f"{what}: node {int(ids[np.argmax(out < 0)])} belongs only to saliva elements")
        return out

    constraints = []
    if pull_open is not None:
        if not np.isfinite(pull_open):
            raise ValueError(f"pull_open must be finite, got {pull_open}")
        upper, lower = mesh.lip_inner_nodes()
        ids = np.concatenate([upper, lower])
        mag = np.concatenate([np.full(len(upper), pull_open / 2), np.full(len(lower), -pull_open / 2)])
        constraints.append(DispConstraint(remap(ids, "pull_open"), 1, mag, load_shape))
    for c, d in enumerate(_as_disp_list(disp)):
        constraints.append(DispConstraint(remap(d.nodes, f"disp {c}"), d.dof, d.magnitude, d.load_shape))
    fixed = new_id[np.asarray(mesh.fixed_nodes)]
    write_niftysim(
        path,
        np.asarray(mesh.nodes)[used],
        new_id[elements],
        mu=mu,
        bulk=bulk,
        density=density,
        fixed_nodes=fixed[fixed >= 0],
        dt=dt,
        total_time=total_time,
        damping=damping,
        hg_kappa=hg_kappa,
        disp=constraints,
        comment=(
            f"jaxlips procedural mouth, tissue only: {len(keep)} H8 of {mesh.num_elements} "
            f"({mesh.num_elements - len(keep)} saliva elements dropped); NH mu={mu} K={bulk} rho={density}"
        ),
    )
    return new_id
