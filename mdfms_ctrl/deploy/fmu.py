"""The design's nonlinear plant as an FMI 2.0 co-simulation FMU, in C (docs/deploy.md, "The plant
as an FMU").

The FMU is the plant the toolbox's closed-loop runs simulate (:func:`~mdfms_ctrl.control.spec.
plant_for`): the design's arm with ``plant_modes`` modes, two-way coupling, the Kloss torque law,
the slideway and screw friction, the drive's frequency limit and slew rate. It steps by the same
ETD2RK scheme as :class:`~mdfms_ctrl.model.simulate.FixedStepIntegrator` at a fixed internal step
(1 ms), the propagators of every quantised torque gradient computed here and written into the C as
tables, so that no Python runs at run time (exported for a controller's sample time, the FMU
steps at the toolbox's sub-step of it: :func:`internal_step`). Inputs ``supply_freq`` (Hz, the
drive's command: the drive slews to it) and ``load_torque`` (N m at the shaft, on top of the
friction); outputs the plant's ``slider_pos``, ``slider_vel``, ``motor_speed``,
``tip_deflection``, ``root_strain``, ``tip_accel``, ``motor_torque`` and ``slip_speed`` (at the
drive's applied frequency). A communication step must
be a whole number of internal steps. The FMI 2.0 headers (Modelica Association, 2-clause BSD)
are shipped with the package.
"""

from __future__ import annotations

import hashlib
import json
import math
import subprocess
import tempfile
import zipfile
from importlib import resources
from pathlib import Path

import numpy as np

from ..checks import check_number
from ..errors import ParameterError, SolverError
from ..model.parameters import Design, design_to_mapping
from ..model.plant import FRICTION_SMOOTHING_SPEED, LINEAR_OUTPUTS, CoupledModel, build_model
from ..model.simulate import FixedStepIntegrator, kloss_levels

__all__ = ["FMU_INPUTS", "FMU_OUTPUTS", "FMU_STEP", "export_plant_fmu", "internal_step"]

FMU_STEP = 1e-3
"""The FMU's longest internal step, s (the simulated plant's ``max_step``)."""

FMU_INPUTS = ("supply_freq", "load_torque")
FMU_OUTPUTS = (*LINEAR_OUTPUTS, "motor_torque", "slip_speed")
MODEL_IDENTIFIER = "mdfms_plant"
_UNITS = {"supply_freq": "Hz", "load_torque": "N.m", "slider_pos": "m", "slider_vel": "m/s",
          "motor_speed": "rad/s", "tip_deflection": "m", "root_strain": "",
          "tip_accel": "m/s2", "motor_torque": "N.m", "slip_speed": "rad/s"}


def internal_step(sample_time: float | None) -> float:
    """The FMU's internal step, s: :data:`FMU_STEP`, or for a controller sample time the
    toolbox's own sub-step of it, ``sample_time / ceil(sample_time / 1 ms)`` (2.5 ms: three of
    0.833 ms), so that the FMU steps as the toolbox's closed loop does."""
    if sample_time is None:
        return FMU_STEP
    sample_time = check_number("--ts", sample_time, "s", low=0, low_open=True, high=1.0)
    return sample_time / max(1, math.ceil(sample_time / FMU_STEP - 1e-9))


def export_plant_fmu(design: Design, out_dir: Path, *, modes: int = 6,
                     sample_time: float | None = None, compiler: str = "cc") -> Path:
    """Write ``out_dir/mdfms_plant.fmu``: the design's plant as an FMI 2.0 co-simulation FMU,
    built for this platform with ``compiler`` (module docstring), its internal step
    :func:`internal_step` of ``sample_time`` (s; default 1 ms); returns its path."""
    if design.model.torque_law == "dq":
        raise ParameterError('model.torque_law = "dq": the plant FMU holds the Kloss plant; the '
                             "induction machine's flux dynamics are not in it yet")
    step = internal_step(sample_time)
    model = build_model(design, modes=modes, coupling="two-way", torque_law="kloss")
    integrator = FixedStepIntegrator(model, step)
    levels, offset, tables = kloss_levels(integrator)
    guid = "{" + hashlib.sha256(json.dumps(design_to_mapping(design), sort_keys=True)
                               .encode()).hexdigest()[:32] + "}"
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory() as scratch:
        root = Path(scratch)
        sources = root / "sources"
        sources.mkdir()
        for header in ("fmi2Functions.h", "fmi2FunctionTypes.h", "fmi2TypesPlatform.h"):
            text = resources.files("mdfms_ctrl.deploy").joinpath("fmi2", header).read_text()
            (sources / header).write_text(text)
        template = resources.files("mdfms_ctrl.deploy").joinpath("fmi2", "mdfms_plant.c")
        (sources / "mdfms_plant.c").write_text(template.read_text())
        (sources / "mdfms_plant_tables.h").write_text(
            _tables_header(model, levels, offset, tables, guid, step))
        (root / "modelDescription.xml").write_text(_model_description(guid, step))
        binaries = root / "binaries" / "linux64"
        binaries.mkdir(parents=True)
        command = [compiler, "-std=c99", "-O2", "-fPIC", "-shared", "-Wall", "-Wextra",
                   "-Werror", "-o", str(binaries / f"{MODEL_IDENTIFIER}.so"),
                   str(sources / "mdfms_plant.c"), "-lm"]
        try:
            built = subprocess.run(command, capture_output=True, text=True, check=False)
        except OSError as exc:
            raise SolverError(f"the FMU could not be built: {compiler!r} did not run ({exc})") \
                from None
        if built.returncode != 0:
            raise SolverError("the FMU's C did not build: " + built.stderr.strip()[:400])
        fmu = out_dir / f"{MODEL_IDENTIFIER}.fmu"
        with zipfile.ZipFile(fmu, "w", zipfile.ZIP_DEFLATED) as archive:
            for path in sorted(root.rglob("*")):
                if path.is_file():
                    archive.write(path, path.relative_to(root).as_posix())
    return fmu


def _array(values: np.ndarray) -> str:
    """A C initialiser of a (nested) array of doubles, each to round trip exactly."""
    if values.ndim == 1:
        return "{" + ", ".join(repr(float(v)) for v in values) + "}"
    return "{" + ", ".join(_array(row) for row in values) + "}"


def _tables_header(model: CoupledModel, levels: int, offset: int,
                   tables: tuple[np.ndarray, np.ndarray, np.ndarray], guid: str,
                   step: float) -> str:
    """The C header of the plant's constants and its propagator tables."""
    e, phi1, phi2 = tables
    c_mech, d_torque = model.output_matrices()
    c = model.drive
    consts = {
        "MDFMS_N": model.n_states, "MDFMS_LEVELS": levels, "MDFMS_LEVEL_OFFSET": offset,
        "MDFMS_OUTPUTS": len(LINEAR_OUTPUTS),
        "MDFMS_H": repr(step),
        "MDFMS_MAX_DF": repr(model.design.drive.max_frequency_rate * step),
        "MDFMS_MAX_FREQUENCY": repr(float(model.design.drive.max_frequency)),
        "MDFMS_TWO_PI_OVER_P": repr(2 * math.pi / c.pole_pairs),
        "MDFMS_K_VF": repr(float(c.vf_gradient)),
        "MDFMS_SLIP_CRITICAL": repr(float(c.critical_slip_speed)),
        "MDFMS_TWO_BREAKDOWN": repr(2 * float(c.breakdown_torque)),
        "MDFMS_QUANTUM": repr(float(c.vf_gradient) / 20),
        "MDFMS_RATIO": repr(float(model.ratio)),
        "MDFMS_FRICTION": repr(float(c.load_torque)),
        "MDFMS_SMOOTHING": repr(FRICTION_SMOOTHING_SPEED),
    }
    lines = ["/* The plant's constants and propagators (generated; do not edit). */",
             "#ifndef MDFMS_PLANT_TABLES_H", "#define MDFMS_PLANT_TABLES_H", "",
             f'#define MDFMS_GUID "{guid}"']
    lines += [f"#define {name} {value}" for name, value in consts.items()]
    lines += ["", f"static const double mdfms_e[{levels}][{model.n_states}][{model.n_states}] = "
              f"{_array(e)};",
              f"static const double mdfms_phi1[{levels}][{model.n_states}] = {_array(phi1)};",
              f"static const double mdfms_phi2[{levels}][{model.n_states}] = {_array(phi2)};",
              f"static const double mdfms_c[{len(LINEAR_OUTPUTS)}][{model.n_states}] = "
              f"{_array(c_mech)};",
              f"static const double mdfms_d_torque[{len(LINEAR_OUTPUTS)}] = {_array(d_torque)};",
              "", "#endif", ""]
    return "\n".join(lines)


def _model_description(guid: str, step: float) -> str:
    """The FMU's modelDescription.xml: its inputs, outputs and co-simulation interface."""
    rows = []
    for ref, name in enumerate((*FMU_INPUTS, *FMU_OUTPUTS)):
        if name in FMU_INPUTS:
            body = '<Real start="0.0"/>'
            attrs = 'causality="input" variability="continuous"'
        else:
            body = "<Real/>"
            attrs = 'causality="output" variability="continuous" initial="calculated"'
        if _UNITS[name]:
            body = body.replace("<Real", f'<Real unit="{_UNITS[name]}"')
        rows.append(f'    <ScalarVariable name="{name}" valueReference="{ref}" {attrs}>\n'
                    f"      {body}\n    </ScalarVariable>")
    outputs = "\n".join(f'      <Unknown index="{len(FMU_INPUTS) + i + 1}"/>'
                        for i in range(len(FMU_OUTPUTS)))
    units = "\n".join(f'    <Unit name="{unit}"/>' for unit in sorted(set(_UNITS.values()) - {""}))
    return f"""<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="2.0" modelName="mdfms_plant" guid="{guid}"
    description="mdfms-ctrl plant: the design's coupled arm, screw and Kloss drive"
    generationTool="mdfms-ctrl" numberOfEventIndicators="0">
  <CoSimulation modelIdentifier="{MODEL_IDENTIFIER}" canHandleVariableCommunicationStepSize="true"
      canBeInstantiatedOnlyOncePerProcess="false" canNotUseMemoryManagementFunctions="true"/>
  <UnitDefinitions>
{units}
  </UnitDefinitions>
  <DefaultExperiment startTime="0.0" stopTime="3.0" stepSize="{step!r}"/>
  <ModelVariables>
{chr(10).join(rows)}
  </ModelVariables>
  <ModelStructure>
    <Outputs>
{outputs}
    </Outputs>
    <InitialUnknowns>
{outputs}
    </InitialUnknowns>
  </ModelStructure>
</fmiModelDescription>
"""
