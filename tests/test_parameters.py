"""Design files: the embedded seed plant, overrides, and the bad-input catalogue (CLI status 2)."""

from __future__ import annotations

import re
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

from mdfms_ctrl import ParameterError, load_design, seed_design
from mdfms_ctrl.cli import main
from mdfms_ctrl.model.parameters import describe_keys, design_to_mapping

ROOT = Path(__file__).resolve().parents[1]


def test_designs_seed_toml_is_the_embedded_default():
    embedded = design_to_mapping(seed_design())
    shipped = design_to_mapping(load_design(ROOT / "designs" / "seed.toml"))
    assert shipped == embedded
    assert embedded["motor"]["pole_pairs"] == 2  # the corrected seed datum
    assert embedded["arm"]["youngs_modulus"] == 197e9


def test_every_key_is_documented_with_the_range_its_message_gives():
    doc = (ROOT / "docs" / "design-files.md").read_text()
    rows = {cells[1].strip("` "): cells[3].strip() for line in doc.splitlines()
            if line.startswith("| `") and len(cells := line.split("|")) > 4}
    for key, spec in describe_keys():
        assert key in rows, key
        assert rows[key].startswith(spec.range_text()), (key, rows[key], spec.range_text())
        assert spec.doc


def test_overrides_parse_toml_and_bare_words(seed):
    d = load_design(None, ["model.coupling=one-way", "arm.tip_mass=0.02", "model.modes=3",
                           'screw.transmission="lead"', "screw.lead=0.01"])
    assert d.model.coupling == "one-way" and d.arm.tip_mass == 0.02 and d.model.modes == 3
    assert d.screw.ratio == pytest.approx(0.01 / (2 * 3.141592653589793))


def test_design_file_round_trip(tmp_path, seed):
    text = (ROOT / "designs" / "seed.toml").read_text()
    text = text.replace("tip_mass = 0.050", "tip_mass = 0.01")
    path = tmp_path / "light.toml"
    path.write_text(text)
    assert load_design(path).arm.tip_mass == 0.01


# (override, fragment the one-line message must contain)
BAD_INPUTS = [
    ("arm.youngs_modulus=197", "arm.youngs_modulus = 197 Pa"),
    ("arm.youngs_modulus=197", "GPa"),
    ("arm.length=800", "millimetres"),
    ("arm.density=7.85", "g/cm^3"),
    ("arm.tip_mass=50", "grams"),
    ("motor.rated_power=2.2", "kW"),
    ("arm.lenght=0.8", "did you mean 'length'"),
    ("motr.pole_pairs=2", "did you mean 'motor'"),
    ("arm.length=nan", "arm.length = nan m is not finite"),
    ("arm.width=inf", "arm.width = inf m is not finite"),
    ("arm.thickness=-0.002", "arm.thickness = -0.002 m is outside the allowed range (0, 0.5] m"),
    ("arm.length=0", "arm.length = 0 m is outside the allowed range (0, 20] m"),
    ("slider.mass=0", "slider.mass = 0 kg"),
    ("arm.density=-1", "arm.density = -1 kg/m^3"),
    ("arm.youngs_modulus=0", "arm.youngs_modulus = 0 Pa"),
    ("screw.efficiency=1.2", "screw.efficiency = 1.2 is outside the allowed range (0, 1]"),
    ("screw.efficiency=0", "screw.efficiency = 0"),
    ("motor.overload_factor=1", "motor.overload_factor = 1 is outside the allowed range (1, 10]"),
    ("motor.overload_factor=0.9", "motor.overload_factor = 0.9"),
    ("motor.pole_pairs=3", "motor.rated_speed_rpm = 1430 rpm is at or above the synchronous"),
    ("motor.rated_speed_rpm=1000", "critical slip s_m = 1.1"),
    ("model.modes=31", "model.modes = 31 is outside the allowed range [1, 30]"),
    ("model.modes=0", "model.modes = 0"),
    ("model.modes=2.5", "model.modes = 2.5 is not an integer"),
    ("arm.length=\"long\"", "arm.length = 'long' has the wrong type"),
    ("arm.length=true", "arm.length = True has the wrong type"),
    ("model.coupling=twoway", "did you mean 'two-way'"),
    ("model.torque_law=linear", "model.torque_law = 'linear' is not allowed"),
    ("screw.lead=0.01", "screw.lead = 0.01 m is given but screw.transmission"),
    ("screw.transmission=lead", "screw.lead is missing"),
    ("model.damping_ratio=1", "model.damping_ratio = 1 is outside the allowed range [0, 1)"),
    ("arm.length", "is not of the form section.key=value"),
]


@pytest.mark.parametrize(("override", "fragment"), BAD_INPUTS)
def test_bad_input_exits_2_with_one_line_naming_the_key(override, fragment, capsys):
    status = main(["modes", "--set", override])
    err = capsys.readouterr().err
    assert status == 2
    assert fragment in err
    assert err.count("\n") == 1 and "Traceback" not in err
    key = override.split("=")[0]
    if "." in key and override.count("=") == 1 and not key.startswith("motr"):
        assert key.split(".")[0] in err


def test_bad_design_files(tmp_path, capsys):
    cases = {
        "missing.toml": None,
        "broken.toml": "[arm\nlength = 1",
        "short.toml": "[arm]\nlength = 0.8\n",
    }
    for name, text in cases.items():
        path = tmp_path / name
        if text is not None:
            path.write_text(text)
        assert main(["plant", "--design", str(path)]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and "Traceback" not in err
    seed_text = (ROOT / "designs" / "seed.toml").read_text()
    data = tomllib.loads(seed_text)
    assert set(data) == {"arm", "slider", "screw", "motor", "drive", "model"}


def test_python_api_raises_value_error():
    with pytest.raises(ValueError, match=r"arm\.tip_mass"):
        load_design(None, ["arm.tip_mass=-1"])
    assert issubclass(ParameterError, ValueError)


def test_console_entry_exits_2_without_traceback():
    proc = subprocess.run([sys.executable, "-m", "mdfms_ctrl", "modes", "--set",
                           "arm.youngs_modulus=197"], capture_output=True, text=True, check=False)
    assert proc.returncode == 2
    assert "Traceback" not in proc.stderr
    assert proc.stderr.strip().startswith("mdfms-ctrl: error: arm.youngs_modulus = 197 Pa")


from hypothesis import given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

KEYS = [key for key, _spec in describe_keys()]


@settings(max_examples=150, deadline=None)
@given(key=st.sampled_from(KEYS),
       value=st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.integers(-10**12, 10**12),
                       st.text(max_size=8), st.booleans()))
def test_any_override_loads_or_fails_with_one_line_naming_the_key(key, value):
    try:
        design = load_design(None, []).replace(**{key: value})
    except ParameterError as exc:
        message = str(exc)
        assert "\n" not in message
        # it names a key (the one set, or the one it contradicts, as rated speed and pole pairs)
        assert re.search(r"\b(arm|slider|screw|motor|drive|model|move)\.[a-z_]+", message), message
    else:
        section, name = key.split(".")
        assert getattr(getattr(design, section), name) == value
