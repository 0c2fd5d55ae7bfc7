"""Property-based test: random mutations of the example projects never reach the user as a traceback.

Each mutated file goes through the real command line (``sispo validate`` and, for a share of the
cases of the small project, ``sispo --batch``); the outcome must be exit 0 or exit 2 with exactly one line on stderr.
"""

from __future__ import annotations

import tomllib
from pathlib import Path

import tomlkit
from hypothesis import HealthCheck, given, settings, strategies as st

from conftest import EXAMPLES, run_cli

TEXTS = {p.name: p.read_text() for p in sorted(EXAMPLES.glob("*.sispo"))}
LEAVES = {
    name: [(s, k) for s, v in tomllib.loads(text).items() if isinstance(v, dict) for k in v]
    for name, text in TEXTS.items()
}

values = st.one_of(
    st.integers(-10**20, 10**20), st.floats(allow_nan=True, allow_infinity=True), st.booleans(),
    st.text(max_size=20), st.sampled_from(["50", "50 kg", "-1 km", "1e999 m", "nan km", "0 s", "auto", "../x",
                                           "2017-02-30T00:00:00 TDB", "10 km/s", "3 deg", "", " "]),
    st.lists(st.integers(-5, 5), max_size=3), st.dictionaries(st.text(max_size=5), st.integers(), max_size=2),
)


def _mutate(data, name, choice, value, key):
    section, field = LEAVES[name][choice % len(LEAVES[name])]
    doc = tomlkit.parse(TEXTS[name])
    op = choice % 4
    if op == 0:
        del doc[section][field]
    elif op == 1:
        doc[section][field] = value
    elif op == 2:
        doc[section][key or "x"] = value
    else:
        doc[key or "x"] = value
    return tomlkit.dumps(doc)




@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(name=st.sampled_from(sorted(TEXTS)), choice=st.integers(0, 10_000), value=values,
       key=st.text(alphabet="abcdefghijklmnopqrstuvwxyz_", max_size=8), truncate=st.integers(0, 3000),
       batch=st.integers(0, 9))
def test_mutated_projects_fail_cleanly(tmp_path_factory, name, choice, value, key, truncate, batch):
    folder = tmp_path_factory.mktemp("fuzz")
    path = folder / name
    try:
        text = _mutate(None, name, choice, value, key)
    except Exception:  # tomlkit cannot represent the value (e.g. NaN key): try a truncation instead
        text = TEXTS[name]
    if truncate % 4 == 0:
        text = text[: truncate]
    path.write_text(text)
    shared_cache = tmp_path_factory.getbasetemp() / "fuzz-cache"  # unchanged upstream work is reused
    run_it = batch == 0 and name == "quick.sispo"  # full runs only of the small project (others: validation)
    argv = ["validate", str(path)] if not run_it else ["--batch", str(path), "-q", "--cache", str(shared_cache),
                                                    "--stages", "scene"]
    code, err = run_cli(argv)
    assert "Traceback" not in err
    # validation never runs a stage: 0 (valid) or 2 (invalid, one line); a batch run may also fail a stage (3)
    assert code in ((0, 2) if argv[0] == "validate" else (0, 2, 3)), (code, err)
    if code in (2, 3):
        assert len(err.strip().splitlines()) == 1, err


# Hostile cases of issue #14: deep nesting, absurd finite values, input paths. Each must end in exit 2 with one
# line naming what is wrong (never exit 0 with the value accepted, never a traceback).
DEPTHS = st.integers(40, 6000)
NESTERS = st.sampled_from([
    lambda n: "x = " + "[" * n + "]" * n,
    lambda n: "x = " + "{a = " * n + "1" + "}" * n,
    lambda n: "[" + ".".join(["a"] * n) + "]\nb = 1",
    lambda n: "x = " + "[{a = " * (n // 2) + "1" + "}]" * (n // 2),
])


@settings(max_examples=25, deadline=None)
@given(depth=DEPTHS, nester=NESTERS)
def test_deep_nesting_fails_cleanly(tmp_path_factory, depth, nester):
    path = tmp_path_factory.mktemp("deep") / "deep.sispo"
    path.write_text(TEXTS["quick.sispo"] + "\n" + nester(depth) + "\n")
    code, err = run_cli(["validate", str(path)])
    assert code == 2 and "Traceback" not in err and len(err.strip().splitlines()) == 1, err
    assert "nesting too deep" in err


ABSURD_FIELDS = {  # field -> (section, key, unit): finite values far outside any mission
    "encounter.distance": ("encounter", "distance", "km"), "instrument.focal_length": ("instrument", "focal_length", "mm"),
    "orbit.a": ("orbit", "a", "au"), "sampling.duration": ("sampling", "duration", "s"),
    "sampling.exposure": ("sampling", "exposure", "s"), "encounter.speed": ("encounter", "speed", "km/s"),
    "instrument.pixel_pitch": ("instrument", "pixel_pitch", "um"), "body.diameter": ("body", "diameter", "m"),
    "instrument.aperture": ("instrument", "aperture", "mm"),
}


@settings(max_examples=60, deadline=None)
@given(field=st.sampled_from(sorted(ABSURD_FIELDS)),
       exponent=st.one_of(st.integers(-323, -30), st.integers(30, 308)), mantissa=st.floats(1.0, 9.99))
def test_absurd_finite_values_fail_cleanly(tmp_path_factory, field, exponent, mantissa):
    section, key, unit = ABSURD_FIELDS[field]
    doc = tomlkit.parse(TEXTS["quick.sispo"])
    doc[section][key] = f"{mantissa:.3f}e{exponent} {unit}"
    path = tmp_path_factory.mktemp("absurd") / "absurd.sispo"
    path.write_text(tomlkit.dumps(doc))
    code, err = run_cli(["validate", str(path)])
    assert code == 2 and "Traceback" not in err and len(err.strip().splitlines()) == 1, err
    assert field in err or field.split(".")[0] in err, err


@settings(max_examples=40, deadline=None)
@given(value=st.one_of(
    st.sampled_from(["/etc/passwd", "../../x.obj", "..", ".", "/", "a/../../b.obj", "//etc/hostname", "~/x.obj"]),
    st.text(alphabet=st.sampled_from(["a", ".", "/", "\0", "\\", " "]), min_size=1, max_size=12)))
def test_input_paths_fail_cleanly(tmp_path_factory, value):
    doc = tomlkit.parse(TEXTS["quick.sispo"])
    doc["body"]["shape"] = "file"
    doc["body"]["shape_file"] = value
    path = tmp_path_factory.mktemp("paths") / "paths.sispo"
    path.write_text(tomlkit.dumps(doc))
    code, err = run_cli(["validate", str(path)])
    assert "Traceback" not in err
    if code == 0:  # a name inside the project folder (not there yet: the scene stage names it) is fine
        resolved = (path.parent / value).resolve()
        assert "\0" not in value and resolved != path.parent and path.parent in resolved.parents, value
    else:
        assert code == 2 and len(err.strip().splitlines()) == 1 and "body.shape_file" in err, (value, err)
