"""NiftySim XML reading: the supported subset, and clear errors for malformed files; the CLI."""

from __future__ import annotations

import numpy as np
import pytest

from jaxlips import ModelFileError, read_niftysim
from jaxlips.cli import main

CUBE = "\n".join(" ".join(str(v) for v in row) for row in [
    [0, 0, 0], [0.1, 0, 0], [0.1, 0.1, 0], [0, 0.1, 0], [0, 0, 0.1], [0.1, 0, 0.1], [0.1, 0.1, 0.1], [0, 0.1, 0.1]])


def xml(elements="0 1 2 3 4 5 6 7", etype="H8", elset='<ElementSet Size="1"><Material Type="NH">'
        '<ElasticParams NumParams="2">1052 52249</ElasticParams></Material>0</ElementSet>',
        constraints="", system="<TimeStep>0.01</TimeStep><TotalTime>1</TotalTime><DampingCoeff>5</DampingCoeff>",
        nodes=CUBE, num_els=1):
    return (f'<?xml version="1.0"?><Model><Nodes DOF="3" NumNodes="8">{nodes}</Nodes>'
            f'<Elements NumEls="{num_els}" Type="{etype}">{elements}</Elements>{elset}{constraints}'
            f"<SystemParams>{system}</SystemParams></Model>")


def write(tmp_path, text, name="m.xml"):
    p = tmp_path / name
    p.write_text(text)
    return p


def test_reads_all_constraint_kinds(tmp_path):
    cons = (
        '<Constraint Type="Fix" DOF="all" NumNodes="4"><Nodes>0 3 4 7</Nodes></Constraint>'
        '<Constraint Type="Disp" DOF="0" NumNodes="2" LoadShape="RAMP"><Nodes>1 2</Nodes>'
        '<Magnitudes Type="DIFFORM">0.01 0.02</Magnitudes></Constraint>'
        '<Constraint Type="Disp" DOF="0" NumNodes="1" LoadShape="STEP"><Nodes>2</Nodes>'
        '<Magnitudes Type="UNIFORM">0.005</Magnitudes></Constraint>'
        '<Constraint Type="Force" DOF="1" NumNodes="2" LoadShape="HILLY"><Nodes>5</Nodes>'
        '<Magnitudes Type="UNIFORM">0.3</Magnitudes></Constraint>'
        '<Constraint Type="Gravity" NumNodes="8" LoadShape="RAMPHOLD"><Nodes>0</Nodes>'
        "<AccelerationMagnitude>9.81</AccelerationMagnitude>"
        "<AccelerationDirection>0 0 -2</AccelerationDirection></Constraint>"
    )
    m = read_niftysim(write(tmp_path, xml(constraints=cons, elset='<ElementSet Size="all"><Material Type="NH">'
                                          '<ElasticParams NumParams="2">10 20</ElasticParams>'
                                          "<Density>1200</Density></Material></ElementSet>")))
    assert m.mu.tolist() == [10] and m.bulk.tolist() == [20] and m.density.tolist() == [1200]
    b = m.bcs
    assert b.prescribed[:, [0, 3, 4, 7]].all() and b.prescribed[0, [1, 2]].all() and not b.prescribed[1, 1]
    assert np.allclose(b.disp[0, 0, [1, 2]], [0.01, 0.02]) and np.isclose(b.disp[1, 0, 2], 0.005)
    assert b.disp_shapes == (1, 2) and b.force_shapes == (3,) and b.gravity_shapes == (4,)
    assert np.allclose(b.force[0, 1, [5, 6]], 0.3)  # single id + NumNodes=2 -> consecutive range
    assert np.allclose(b.gravity[0], [0, 0, -9.81]) and b.gravity_mask.sum() == 8
    assert m.num_updates == 101 and m.damping == 5 and m.hg_kappa == 0.075


@pytest.mark.parametrize(
    "text, message",
    [
        ("<Model><Nodes>", "not well-formed XML"),
        (xml(etype="T4"), "element type not supported (only H8 hexahedra)"),
        (xml(elements="0 1 2 3 4 5 6"), "7 node ids is not a multiple of 8"),
        (xml(elements="0 1 2 3 4 5 6 9"), "element 0 refers to node(s) [0, 1, 2, 3, 4, 5, 6, 9] outside 0..7"),
        (xml(elements="0 1 2 3 4 5 6 6"), "element 0 repeats a node"),
        (xml(num_els=2), "NumEls=2 but 1 elements are listed"),
        (xml(elset=""), "element 0 belongs to no <ElementSet>"),
        (xml(elset='<ElementSet Size="1"><Material Type="TI"></Material>0</ElementSet>'),
         "material Type='TI' not supported (only NH"),
        (xml(elset='<ElementSet Size="1"><Material Type="NH"><ElasticParams>1</ElasticParams></Material>0</ElementSet>'),
         "NH needs 2 numbers (shear μ, bulk K), found 1"),
        (xml(elset='<ElementSet Size="1"><Material Type="NH"><ElasticParams>1 2</ElasticParams></Material>3</ElementSet>'),
         "element ids: id 3 is out of range (0..0)"),
        (xml(constraints='<Constraint Type="Pressure" DOF="0"><Nodes>0</Nodes></Constraint>'),
         "constraint type not supported"),
        (xml(constraints='<Constraint Type="Disp" DOF="x" NumNodes="1" LoadShape="RAMP"><Nodes>0</Nodes></Constraint>'),
         "DOF='x' must be 0, 1, 2 or all"),
        (xml(constraints='<Constraint Type="Disp" DOF="0" NumNodes="1" LoadShape="WIGGLE"><Nodes>0</Nodes>'
             '<Magnitudes Type="UNIFORM">1</Magnitudes></Constraint>'), "unknown LoadShape 'WIGGLE'"),
        (xml(constraints='<Constraint Type="Disp" DOF="0" NumNodes="2" LoadShape="RAMP"><Nodes>0 1</Nodes>'
             '<Magnitudes Type="DIFFORM">1 2 3</Magnitudes></Constraint>'), "expected 2 numbers (one per node), found 3"),
        (xml(constraints='<Constraint Type="Fix" DOF="0" NumNodes="3"><Nodes>0 1</Nodes></Constraint>'),
         "expected 3 ids, found 2"),
        (xml(system="<TotalTime>1</TotalTime>"), "<TimeStep> is missing"),
        (xml(nodes="0 0 x"), "<Nodes>: not a list of numbers"),
    ],
)
def test_malformed_files_get_a_clear_error(tmp_path, text, message):
    with pytest.raises(ModelFileError) as err:
        read_niftysim(write(tmp_path, text))
    assert message in str(err.value)


def test_cli_writes_final_displacements(shared, tmp_path, capsys):
    model = shared("reference", "niftysim", "models", "single_hex_uniaxial.xml")
    ref = shared("reference", "niftysim", "outputs", "single_hex_uniaxial_U_final.txt")
    out = tmp_path / "U.txt"
    assert main(["niftysim", str(model), "--out", str(out), "--dtype", "float64", "--compare", str(ref)]) == 0
    rows = np.loadtxt(out, comments="#")
    assert rows.shape == (8, 4) and np.array_equal(rows[:, 0], np.arange(8))
    expected = np.loadtxt(ref, comments="#")
    assert np.abs(rows[:, 1:] - expected[:, 1:]).max() < 2e-4 * np.abs(expected[:, 1:]).max()
    line = capsys.readouterr().out.strip()
    assert line.startswith("max |u - u_ref| = ") and "% of the largest reference displacement" in line
    assert line.endswith(": agrees (agreement: within 0.1 %)"), line  # a verdict, not a bare number (#14 item 8)


def test_compare_says_when_the_result_differs(shared, tmp_path):
    from jaxlips.cli.niftysim import agreement_line

    ref = shared("reference", "niftysim", "outputs", "single_hex_uniaxial_U_final.txt")
    u = np.loadtxt(ref, comments="#")[:, 1:]
    line, ok = agreement_line(u, ref)
    assert ok and line.startswith("max |u - u_ref| = 0.00e+00") and ": agrees" in line
    line, ok = agreement_line(u * 1.05, ref)
    assert not ok and "= 5 % of the largest" in line and ": DIFFERS (agreement: within 0.1 %)" in line


def test_cli_bad_input_is_one_line_and_nonzero(tmp_path, capsys):
    bad = write(tmp_path, xml(etype="T4"))
    assert main(["niftysim", str(bad), "--out", str(tmp_path / "U.txt")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith("jaxlips niftysim: error: <Elements Type='T4'>: element type not supported")
    assert not (tmp_path / "U.txt").exists()
    assert main(["niftysim", str(tmp_path / "missing.xml")]) == 2
    assert "no such model file" in capsys.readouterr().err
