"""NiftySim XML model files (the subset used by H8 / neo-Hookean TLED models).

Supported: ``<Nodes DOF="3">``, ``<Elements Type="H8">``, ``<ElementSet>`` with ``<Material
Type="NH">`` (``<ElasticParams>`` μ K, optional ``<Density>``), ``<Constraint>`` of type Fix, Disp,
Force and Gravity with ``DOF`` 0/1/2/all, load shapes POLY345/RAMP/STEP/HILLY/RAMPHOLD and
``<Magnitudes Type="UNIFORM|DIFFORM">``, and ``<SystemParams>`` (TimeStep, TotalTime, DampingCoeff,
HGKappa, Density). Ids are 0-based; a single id where ``Size``/``NumNodes`` > 1 means a consecutive
range starting at that id; ``Size="all"`` means every element. Anything else that would change the
physics (other element types or materials, pressure/traction loads, contacts) is refused with a
message that names it, rather than silently ignored.
"""

from __future__ import annotations

import os
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from jaxlips.errors import ModelFileError
from jaxlips.io.atomic import atomic_path
from jaxlips.fem.loads import LoadShape
from jaxlips.fem.model import BoundaryConditions, TLEDModel, make_model

__all__ = ["NiftySimModel", "read_niftysim", "write_displacements"]


@dataclass
class NiftySimModel:
    """The content of a NiftySim model file, as NumPy arrays (SI units, 0-based ids)."""

    nodes: np.ndarray  # (N, 3)
    elements: np.ndarray  # (E, 8)
    mu: np.ndarray  # (E,)
    bulk: np.ndarray  # (E,)
    density: np.ndarray  # (E,)
    bcs: BoundaryConditions
    dt: float
    total_time: float
    damping: float
    hg_kappa: float
    path: Path | None = None
    constraints: list[str] = field(default_factory=list)

    @property
    def num_updates(self) -> int:
        """NiftySim's number of updates, int(T/Δt + 0.5) + 1."""
        return int(self.total_time / self.dt + 0.5) + 1

    def to_tled(self, dtype=np.float64, **kwargs) -> TLEDModel:
        """Build the :class:`~jaxlips.fem.model.TLEDModel` (keyword arguments go to ``make_model``)."""
        return make_model(
            self.nodes,
            self.elements,
            mu=self.mu,
            bulk=self.bulk,
            density=self.density,
            dt=self.dt,
            total_time=self.total_time,
            damping=self.damping,
            hg_kappa=self.hg_kappa,
            bcs=self.bcs,
            dtype=dtype,
            **kwargs,
        )


def _numbers(text: str | None, what: str, dtype=float) -> np.ndarray:
    try:
        return np.array((text or "").split(), dtype=dtype)
    except ValueError as exc:
        raise ModelFileError(f"{what}: not a list of numbers ({exc})") from None


def _all_text(elem: ET.Element) -> str:
    """An element's own text plus the tails of its children (ids written around child tags)."""
    parts = [elem.text or ""] + [child.tail or "" for child in elem]
    return " ".join(parts)


def _ids(text: str, count: int | None, limit: int, what: str) -> np.ndarray:
    vals = _numbers(text, what)
    if vals.size and not np.all(vals == np.round(vals)):
        raise ModelFileError(f"{what}: ids must be integers")
    ids = vals.astype(np.int64)
    if count is not None and ids.size == 1 and count > 1:  # a single id means a consecutive range
        ids = ids[0] + np.arange(count)
    if count is not None and ids.size != count:
        raise ModelFileError(f"{what}: expected {count} ids, found {ids.size}")
    if ids.size and (ids.min() < 0 or ids.max() >= limit):
        bad = ids[(ids < 0) | (ids >= limit)][0]
        raise ModelFileError(f"{what}: id {bad} is out of range (0..{limit - 1})")
    return ids


def _int_attr(elem: ET.Element, name: str, what: str) -> int | None:
    val = elem.get(name)
    if val is None:
        return None
    try:
        return int(val)
    except ValueError:
        raise ModelFileError(f"{what}: attribute {name}={val!r} is not an integer") from None


def _child_float(parent: ET.Element, tag: str, what: str, default: float | None = None) -> float:
    child = parent.find(tag)
    if child is None:
        if default is None:
            raise ModelFileError(f"{what}: <{tag}> is missing")
        return default
    vals = _numbers(child.text, f"{what} <{tag}>")
    if vals.size != 1:
        raise ModelFileError(f"{what} <{tag}>: expected one number, found {vals.size}")
    return float(vals[0])


_DOFS = {"0": (0,), "1": (1,), "2": (2,), "all": (0, 1, 2)}


def read_niftysim(path: str | os.PathLike) -> NiftySimModel:
    """Parse a NiftySim XML model.

    Raises:
        FileNotFoundError: no such file.
        ModelFileError: malformed or unsupported content; the message names the part and the problem.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no such model file: {path}")
    try:
        root = ET.parse(path).getroot()
    except ET.ParseError as exc:
        raise ModelFileError(f"{path.name}: not well-formed XML ({exc})") from None
    if root.tag != "Model":
        raise ModelFileError(f"{path.name}: root element is <{root.tag}>, expected <Model>")

    # ---- nodes
    nodes_el = root.find("Nodes")
    if nodes_el is None:
        raise ModelFileError(f"{path.name}: <Nodes> is missing")
    if nodes_el.get("DOF", "3") != "3":
        raise ModelFileError(f"<Nodes>: DOF={nodes_el.get('DOF')} is not supported (3 only)")
    coords = _numbers(nodes_el.text, "<Nodes>")
    if coords.size % 3:
        raise ModelFileError(f"<Nodes>: {coords.size} coordinates is not a multiple of 3")
    nodes = coords.reshape(-1, 3)
    n_nodes = _int_attr(nodes_el, "NumNodes", "<Nodes>")
    if n_nodes is not None and n_nodes != len(nodes):
        raise ModelFileError(f"<Nodes>: NumNodes={n_nodes} but {len(nodes)} nodes are listed")
    if not np.all(np.isfinite(nodes)):
        raise ModelFileError(f"<Nodes>: node {int(np.argmax(~np.isfinite(nodes).all(1)))} has a non-finite coordinate")

    # ---- elements
    elems_el = root.findall("Elements")
    if not elems_el:
        raise ModelFileError(f"{path.name}: <Elements> is missing")
    if len(elems_el) > 1:
        raise ModelFileError("more than one <Elements> block is not supported")
    elems_el = elems_el[0]
    etype = elems_el.get("Type", "")
    if etype != "H8":
        raise ModelFileError(f"<Elements Type={etype!r}>: element type not supported (only H8 hexahedra)")
    conn_flat = _numbers(elems_el.text, "<Elements>")
    if conn_flat.size % 8:
        raise ModelFileError(f"<Elements>: {conn_flat.size} node ids is not a multiple of 8 (H8 has 8 per element)")
    conn = conn_flat.reshape(-1, 8)
    if not np.all(conn == np.round(conn)):
        raise ModelFileError("<Elements>: node ids must be integers")
    conn = conn.astype(np.int64)
    n_el = _int_attr(elems_el, "NumEls", "<Elements>")
    if n_el is not None and n_el != len(conn):
        raise ModelFileError(f"<Elements>: NumEls={n_el} but {len(conn)} elements are listed")
    bad = np.flatnonzero(((conn < 0) | (conn >= len(nodes))).any(1))
    if bad.size:
        raise ModelFileError(
            f"element {bad[0]} refers to node(s) {conn[bad[0]].tolist()} outside 0..{len(nodes) - 1}"
        )
    dup = np.flatnonzero([len(set(r)) < 8 for r in conn])
    if dup.size:
        raise ModelFileError(f"element {dup[0]} repeats a node: {conn[dup[0]].tolist()}")
    n_el = len(conn)

    # ---- system parameters
    sp = root.find("SystemParams")
    if sp is None:
        raise ModelFileError(f"{path.name}: <SystemParams> is missing")
    dt = _child_float(sp, "TimeStep", "<SystemParams>")
    total_time = _child_float(sp, "TotalTime", "<SystemParams>")
    damping = _child_float(sp, "DampingCoeff", "<SystemParams>", 0.0)
    hg_kappa = _child_float(sp, "HGKappa", "<SystemParams>", 0.075)
    sys_density = _child_float(sp, "Density", "<SystemParams>", 1000.0)
    if not dt > 0:
        raise ModelFileError(f"<SystemParams> <TimeStep>: must be positive, got {dt}")
    if not total_time > 0:
        raise ModelFileError(f"<SystemParams> <TotalTime>: must be positive, got {total_time}")
    if damping < 0 or hg_kappa < 0:
        raise ModelFileError("<SystemParams>: DampingCoeff and HGKappa must not be negative")

    # ---- element sets and materials
    mu = np.full(n_el, np.nan)
    bulk = np.full(n_el, np.nan)
    density = np.full(n_el, np.nan)
    for k, es in enumerate(root.findall("ElementSet")):
        what = f"<ElementSet> {k}"
        mat = es.find("Material")
        if mat is None:
            raise ModelFileError(f"{what}: <Material> is missing")
        mtype = mat.get("Type", "")
        if mtype != "NH":
            raise ModelFileError(f"{what}: material Type={mtype!r} not supported (only NH, neo-Hookean)")
        params_el = mat.find("ElasticParams")
        if params_el is None:
            raise ModelFileError(f"{what}: <ElasticParams> is missing")
        params = _numbers(params_el.text, f"{what} <ElasticParams>")
        if params.size != 2:
            raise ModelFileError(f"{what} <ElasticParams>: NH needs 2 numbers (shear μ, bulk K), found {params.size}")
        if not (params > 0).all():
            raise ModelFileError(f"{what} <ElasticParams>: μ and K must be positive, got {params.tolist()}")
        rho = sys_density
        for holder in (mat, es):
            if holder.find("Density") is not None:
                rho = _child_float(holder, "Density", what)
        if not rho > 0:
            raise ModelFileError(f"{what} <Density>: must be positive, got {rho}")
        size = es.get("Size")
        if size is None:
            raise ModelFileError(f"{what}: attribute Size is missing")
        if size.strip().lower() == "all":
            ids = np.arange(n_el)
        else:
            ids = _ids(_all_text(es), _int_attr(es, "Size", what), n_el, f"{what} element ids")
        mu[ids], bulk[ids], density[ids] = params[0], params[1], rho
    missing = np.flatnonzero(np.isnan(mu))
    if missing.size:
        raise ModelFileError(f"element {missing[0]} belongs to no <ElementSet> ({missing.size} such element(s))")

    # ---- constraints
    prescribed = np.zeros((3, len(nodes)), bool)
    disp, disp_shapes, force, force_shapes = [], [], [], []
    grav, grav_mask, grav_shapes = [], [], []
    kinds = []
    for k, con in enumerate(root.findall("Constraint")):
        ctype = con.get("Type", "")
        what = f"<Constraint> {k} (Type={ctype!r})"
        if ctype not in ("Fix", "Disp", "Force", "Gravity"):
            raise ModelFileError(f"{what}: constraint type not supported (Fix, Disp, Force, Gravity)")
        kinds.append(ctype)
        nodes_c = con.find("Nodes")
        if nodes_c is None:
            raise ModelFileError(f"{what}: <Nodes> is missing")
        ids = _ids(nodes_c.text, _int_attr(con, "NumNodes", what), len(nodes), f"{what} node ids")
        if ctype == "Gravity":
            dofs = (0, 1, 2)
        else:
            dof = con.get("DOF", "")
            if dof not in _DOFS:
                raise ModelFileError(f"{what}: DOF={dof!r} must be 0, 1, 2 or all")
            dofs = _DOFS[dof]
        if ctype == "Fix":
            for d in dofs:
                prescribed[d, ids] = True
            continue
        try:
            shape = LoadShape.parse(con.get("LoadShape", ""))
        except ValueError as exc:
            raise ModelFileError(f"{what}: {exc}") from None
        if ctype == "Gravity":
            g = _child_float(con, "AccelerationMagnitude", what)
            dir_el = con.find("AccelerationDirection")
            if dir_el is None:
                raise ModelFileError(f"{what}: <AccelerationDirection> is missing")
            dvec = _numbers(dir_el.text, f"{what} <AccelerationDirection>")
            if dvec.size != 3:
                raise ModelFileError(f"{what} <AccelerationDirection>: expected 3 numbers, found {dvec.size}")
            norm = np.linalg.norm(dvec)
            if norm == 0:
                raise ModelFileError(f"{what} <AccelerationDirection>: zero vector")
            mask = np.zeros(len(nodes))
            mask[ids] = 1.0
            grav.append(g * dvec / norm)
            grav_mask.append(mask)
            grav_shapes.append(int(shape))
            continue
        mags_el = con.find("Magnitudes")
        if mags_el is None:
            raise ModelFileError(f"{what}: <Magnitudes> is missing")
        mags = _numbers(mags_el.text, f"{what} <Magnitudes>")
        mtype = mags_el.get("Type", "UNIFORM").strip().upper()
        if mtype == "UNIFORM":
            if mags.size != 1:
                raise ModelFileError(f"{what} <Magnitudes Type=UNIFORM>: expected 1 number, found {mags.size}")
            per = np.full((len(ids), len(dofs)), mags[0])
        elif mtype == "DIFFORM":
            if mags.size == len(ids):
                per = np.repeat(mags[:, None], len(dofs), axis=1)
            elif mags.size == len(ids) * len(dofs):
                per = mags.reshape(len(ids), len(dofs))
            else:
                raise ModelFileError(
                    f"{what} <Magnitudes Type=DIFFORM>: expected {len(ids)} numbers (one per node), found {mags.size}"
                )
        else:
            raise ModelFileError(f"{what} <Magnitudes>: Type={mtype!r} must be UNIFORM or DIFFORM")
        block = np.zeros((3, len(nodes)))
        for j, d in enumerate(dofs):
            np.add.at(block[d], ids, per[:, j])
        if ctype == "Disp":
            for d in dofs:
                prescribed[d, ids] = True
            disp.append(block)
            disp_shapes.append(int(shape))
        else:
            force.append(block)
            force_shapes.append(int(shape))
    for tag in ("Contact", "ContactSurface", "ContactPlate", "ContactCylinder", "ContactSphere", "ShellElementSet"):
        if root.find(tag) is not None:
            raise ModelFileError(f"<{tag}> is not supported")

    n = len(nodes)
    bcs = BoundaryConditions(
        prescribed=prescribed,
        disp=np.array(disp).reshape(-1, 3, n),
        force=np.array(force).reshape(-1, 3, n),
        gravity=np.array(grav).reshape(-1, 3),
        gravity_mask=np.array(grav_mask).reshape(-1, n),
        disp_shapes=tuple(disp_shapes),
        force_shapes=tuple(force_shapes),
        gravity_shapes=tuple(grav_shapes),
    )
    return NiftySimModel(
        nodes=nodes,
        elements=conn,
        mu=mu,
        bulk=bulk,
        density=density,
        bcs=bcs,
        dt=dt,
        total_time=total_time,
        damping=damping,
        hg_kappa=hg_kappa,
        path=path,
        constraints=kinds,
    )


def write_displacements(path: str | os.PathLike, u: np.ndarray, header: str | None = None) -> None:
    """Write ``node ux uy uz`` rows (0-based ids, full precision) atomically (temp file + rename)."""
    path = Path(path)
    u = np.asarray(u)
    fmt = "%.17g" if u.dtype == np.float64 else "%.9g"
    with atomic_path(path) as tmp, open(tmp, "w") as fh:
        if header:
            for line in header.splitlines():
                fh.write(f"# {line}\n")
        np.savetxt(fh, np.column_stack([np.arange(len(u)), u]), fmt=["%d", fmt, fmt, fmt])
