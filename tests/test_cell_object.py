"""The cell is parsed once, into frozen typed sections, and every consumer takes them (issue 19).

docs/cell-format.md, "One cell object". The reads are watched with
``armcal.cell_config.fields.recording_ranges``, which sees every number read from any file.
"""

from __future__ import annotations

import ast
import dataclasses
from collections import Counter
from pathlib import Path

import pytest

from armcal.cell_config import ROOT
from armcal.cell_config.errors import ConfigError
from armcal.cell_config.fields import Fields, recording_ranges
from armcal.drivers.cell import load_cell, parse_cell, read_cell_data

REPO = Path(__file__).resolve().parents[1]
CELLS = sorted(p.name for p in (ROOT / "cells").glob("*.yaml"))


def _cell_reads(reads, source: str) -> Counter:
    return Counter(key for src, key, *_ in reads if Path(src) == Path(source))


@pytest.mark.parametrize("name", CELLS)
def test_the_check_before_a_run_reads_every_key_of_the_cell_once(name):
    """``armcal run``'s check of the whole cell (every section, the world, both backends) reads
    each number of the cell file once: a key read twice is a second parse, which could give it
    a second range or a second default."""
    from armcal.tools.run import _check_cell

    path = str(ROOT / "cells" / name)
    with recording_ranges() as reads:
        _check_cell(path)
    twice = {key: n for key, n in _cell_reads(reads, path).items() if n > 1 and "[]" not in key}
    assert not twice, twice


@pytest.mark.parametrize("name", ["sim-edv6007.yaml", "sim-ur10e.yaml", "sim-edv6007-ur.yaml"])
def test_nothing_reads_the_cell_after_it_is_loaded(name):
    """Everything a run builds from the cell (the routine's context, the world three times as
    the run does, both backends, the simulator) takes the parsed sections: no number of the
    cell file is read again once load_cell has returned."""
    from armcal.drivers.cell import open_camera, open_controller
    from armcal.drivers.sim.controller import start_sim_controller
    from armcal.drivers.sim.world import SimulatedWorld
    from armcal.tools.routine.runner import CellContext

    cell = load_cell(f"cells/{name}")
    with recording_ranges() as reads:
        ctx = CellContext.from_cell(cell)
        world = SimulatedWorld.from_cell(cell, robot=ctx.robot, layout=ctx.layout)
        SimulatedWorld.from_cell(cell)
        with start_sim_controller(cell, robot=ctx.robot, layout=ctx.layout, port=0) as sim:
            live = sim.controller_cell(cell)
            open_controller(live, robot=ctx.robot, connect=False).close()
            open_camera(live, world=world, open=False).close()
    assert not _cell_reads(reads, cell.source), _cell_reads(reads, cell.source)


def test_the_cell_and_its_sections_are_frozen():
    cell = load_cell("cells/sim-edv6007.yaml")
    for obj, field in ((cell, "name"), (cell.safety, "max_joint_speed_deg_s"), (cell.camera, "backend"),
                       (cell.controller, "backend"), (cell.routine, "sphere_points"),
                       (cell.simulation, "seed"), (cell.simulation.arm, "payload_kg")):
        with pytest.raises(dataclasses.FrozenInstanceError):
            setattr(obj, field, None)
    with pytest.raises(TypeError):          # the backend's options are read-only too
        cell.controller.options["port"] = 1  # type: ignore[index]


def test_the_sections_hold_typed_values_in_the_files_units():
    cell = load_cell("cells/sim-edv6007.yaml")
    data = cell.data
    assert cell.safety.max_joint_speed_deg_s == data["safety"]["max_joint_speed_deg_s"]
    assert cell.robot.name and cell.robot_file.is_file() and cell.board_file.is_file()
    assert cell.camera.backend == "simulated" and cell.camera.model is None     # step 0 calibrates
    assert cell.camera.simulated_model.image_size == (1920, 1080)
    assert cell.controller.backend == "modbus_tcp"
    assert cell.controller.options["register_map"].name              # the map, loaded at parse
    assert cell.routine.sphere_points == data["routine"]["sphere"]["points"]
    assert cell.simulation.seed == data["simulation"]["seed"]
    assert cell.simulation.print is not None and cell.simulation.image.jpeg_quality is not None


def test_a_section_the_file_leaves_out_is_refused_where_it_is_needed():
    from armcal.drivers.cell import open_controller
    from armcal.drivers.sim.world import SimulatedWorld

    cell = parse_cell({"name": "bare"}, "bare.yaml")
    assert (cell.robot, cell.safety, cell.camera, cell.simulation) == (None, None, None, None)
    with pytest.raises(ConfigError, match=r"^bare.yaml: robot: missing$"):
        open_controller(cell)
    with pytest.raises(ConfigError, match=r"^bare.yaml: simulation: missing$"):
        SimulatedWorld.from_cell(cell)
    with pytest.raises(ConfigError, match=r"^bare.yaml: routine.mount_guess: missing: the camera's rough mount"):
        cell.require_routine()


@pytest.mark.parametrize("section, key, value, message", [
    ("safety", "max_step_deg", 0, r"safety.max_step_deg: expected a number >= 0.001, got 0"),
    ("controller", "timeout_s", "1", r"controller.timeout_s: expected a finite number, got '1'"),
    ("camera", "stale_frames", -1, r"camera.stale_frames: expected an integer >= 0, got -1"),
    ("routine", "retries", 9, r"routine.retries: expected an integer <= 5, got 9"),
    ("simulation", "time_scale", 0, r"simulation.time_scale: expected a number >= 0.001, got 0"),
])
def test_every_section_is_checked_when_the_cell_is_read(section, key, value, message):
    data, source = read_cell_data("cells/sim-edv6007.yaml")
    data[section][key] = value
    with pytest.raises(ConfigError, match=rf"^{source}: {message}$"):
        parse_cell(data, source)


def test_a_gravity_compliance_range_below_zero_is_refused_when_read():
    """Was drawn first and refused only when the draw came out negative (a cell that worked
    with one seed failed with the next); now the value as written is checked."""
    data, source = read_cell_data("cells/sim-edv6007.yaml")
    data["simulation"]["arm"]["gravity_compliance_deg"] = {"joint2": [-0.01, 0.02]}
    with pytest.raises(ConfigError, match=r"simulation.arm.gravity_compliance_deg.joint2: expected a "
                                          r"non-negative deflection"):
        parse_cell(data, source)


def test_the_ranges_are_drawn_as_before():
    """A [lo, hi] value is kept as written and drawn by the world from the seed's stream, in
    the order it always was: the numbers below are what the world drew for this cell before
    the cell object (main at 99cb29a), to the last bit."""
    from armcal.drivers.sim.world import SimulatedWorld

    data, source = read_cell_data("cells/sim-edv6007.yaml")
    sim = data["simulation"]
    sim["print"] = {"scale_x_pct": [0.05, 0.5], "bow_y_mm": [0.1, 0.4], "waviness": {"amplitude_mm": [0.01, 0.1]}}
    sim["camera_error"] = {"fx_pct": [0.1, 0.5], "cx_px": [1.0, 3.0]}
    sim["arm"] = {"backlash_deg": [0.002, 0.01], "gravity_compliance_deg": {"joint3": [0.005, 0.03]},
                  "thermal": {"growth_ppm": [10, 50]}}
    cell = parse_cell(data, source)
    assert cell.simulation.print.scale_x_pct == (0.05, 0.5)
    w = SimulatedWorld.from_cell(cell)
    ps, cam, arm = w.print_shape, w.render_camera, w.arm_errors
    assert (ps.scale_x, ps.bow_y_mm, ps.wave_amplitude_mm) == (0.0006381852759567209, 0.28966065781385897,
                                                               0.07318093832479244)
    assert (cam.fx, cam.principal_point[0]) == (556.3997972954118, 961.4649058472902)
    assert arm.backlash_deg.tolist() == [0.005903647348758506, 0.009438124111017467, 0.00336194036578289,
                                         0.0060909930020104424, 0.0070495917265403175, 0.005530631003370305]
    assert (arm.gravity_compliance_deg[2], arm.thermal_growth_ppm) == (0.028482788681499893, 40.31946954405626)


def test_fields_readers_do_not_shadow_builtins():
    assert not {"str", "bool", "list", "int", "float", "dict"} & set(vars(Fields))
    f = Fields({"a": "x", "b": True, "c": [1]}, "f.yaml")
    assert (f.text("a"), f.flag("b"), f.items("c")) == ("x", True, [1])


def test_no_function_of_cell_config_is_over_100_lines():
    long = []
    for path in (REPO / "cell_config").rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
                lines = node.end_lineno - node.lineno + 1
                if lines > 100:
                    long.append(f"{path.relative_to(REPO)}: {node.name}: {lines} lines")
    assert not long, long


def test_armcal_run_reads_the_cell_file_once(capsys):
    """`armcal run` loads the cell once: its check, the session folder's check and the live
    session all take the one Cell (a dry run: it opens the simulator and the devices too)."""
    from armcal.tools import run

    path = str(ROOT / "cells" / "sim-edv6007-ideal.yaml")      # a camera model: a dry run plans all
    with recording_ranges() as reads:
        assert run.main(["--cell", path, "--dry-run", "--quiet"]) == 0
    twice = {key: n for key, n in _cell_reads(reads, path).items() if n > 1 and "[]" not in key}
    assert not twice, twice
