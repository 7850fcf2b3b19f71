"""emulators.config: the key -> line scan against tomllib, the bounds before parsing, the
typed models' round trips and one error format for every file kind."""

import json
import tomllib

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from emulators import config
from emulators.bench import check_bench, load_bench, resolve
from emulators.clock import VirtualClock
from emulators.config import MAX_FILE_BYTES, BenchError, ConfigError, FaultPlanError, RigError, ScenarioError, scan
from emulators.faults import FaultPlan, plans_from_toml
from emulators.rig import build_rig
from emulators.world.scenario import load_scenario, parse_scenario
from examples_budget import examples

# ---------------------------------------------------------------- a TOML writer that knows its lines
#
# The writer renders a random document in a random style (header tables, arrays of tables,
# dotted keys, inline tables, one-line or multi-line arrays, every string kind, comments) and
# records the line on which it wrote each key and each array element. It is independent of
# the scan under test; tomllib checks that it wrote what it meant.

bare_keys = st.from_regex(r"[A-Za-z_][A-Za-z0-9_-]{0,6}", fullmatch=True)
odd_keys = st.text(st.sampled_from("ab.c \"'\\#=[]{}é\t"), min_size=1, max_size=6)
keys = st.one_of(bare_keys, bare_keys, odd_keys)
text_values = st.text(st.sampled_from("ab \"'\\#=[]{}\n\té,"), max_size=12)
scalars = st.one_of(
    st.integers(-(10**6), 10**6), st.booleans(), text_values, st.floats(allow_nan=False, allow_infinity=False, width=32)
)


def key_text(k, style):
    if config._BARE.match(k) and style == 0:
        return k
    if "'" not in k and "\n" not in k and style == 1:
        return f"'{k}'"
    return json.dumps(k, ensure_ascii=False)


class Writer:
    def __init__(self, draw):
        self.draw, self.lines, self.where = draw, [], {}

    def emit(self, text, path=None):
        """Append text (may hold newlines); ``path`` is recorded at the line the text starts."""
        if path is not None:
            self.where.setdefault(path, len(self.lines) + 1)
        self.lines.extend(text.split("\n"))

    def cont(self, text, path=None):
        """Continue the last line."""
        if path is not None:
            self.where.setdefault(path, len(self.lines))
        parts = text.split("\n")
        self.lines[-1] += parts[0]
        self.lines.extend(parts[1:])

    def string(self, s):
        kind = self.draw(st.integers(0, 3))
        if kind == 1 and "'" not in s and "\n" not in s:
            return f"'{s}'"
        # multi-line kinds: TOML trims a newline right after the opening delimiter
        if kind == 2 and "'''" not in s and not s.endswith("'") and "\r" not in s:
            return f"'''\n{s}'''"
        if kind == 3 and "\r" not in s:
            body = s.replace("\\", "\\\\").replace('"', '\\"')
            return f'"""\n{body}"""'
        return json.dumps(s, ensure_ascii=False)

    def value(self, v, path, inline_only=False):
        """Render v after 'key = ' on the current line."""
        if isinstance(v, bool):
            self.cont("true" if v else "false")
        elif isinstance(v, (int, float)):
            self.cont(repr(v) if isinstance(v, int) else repr(float(v)))
        elif isinstance(v, str):
            self.cont(self.string(v))
        elif isinstance(v, list):
            multi = self.draw(st.booleans())
            self.cont("[")
            for i, item in enumerate(v):
                if multi:
                    if self.draw(st.booleans()):
                        self.emit('  # c [ "')
                    self.emit("  ", (*path, i))
                else:
                    self.cont(" ", (*path, i))
                self.value(item, (*path, i), inline_only=True)
                self.cont(",")
            if multi:
                self.emit("]")
            else:
                self.cont("]")
        else:  # an inline table
            self.cont("{")
            for j, (k, item) in enumerate(v.items()):
                self.cont((", " if j else " ") + key_text(k, self.draw(st.integers(0, 2))) + " = ", (*path, k))
                self.value(item, (*path, k), inline_only=True)
            self.cont(" }")

    def keyvals(self, table, path):
        """The scalars, arrays and inline tables of a table, one key a line."""
        for k, v in table.items():
            if (
                isinstance(v, dict)
                and v
                and self.draw(st.booleans())
                and all(not isinstance(x, (dict, list)) for x in v.values())
            ):
                for k2, v2 in v.items():  # dotted keys: k.k2 = v2
                    self.emit(f"{key_text(k, 0)} . {key_text(k2, 2)} = ", (*path, k, k2))
                    self.where.setdefault((*path, k), len(self.lines))
                    self.value(v2, (*path, k, k2))
                continue
            self.emit(f"{key_text(k, self.draw(st.integers(0, 2)))} = ", (*path, k))
            self.value(v, (*path, k))
            if self.draw(st.booleans()):
                self.cont("  # = [ ' \"")


leaf = st.recursive(
    scalars,
    lambda inner: st.one_of(st.lists(inner, max_size=3), st.dictionaries(keys, inner, max_size=3)),
    max_leaves=6,
)


@st.composite
def documents(draw):
    """(text, data, where): a TOML text, what it means, and the line of every path written."""
    w = Writer(draw)
    top = draw(st.dictionaries(keys, leaf, max_size=4))
    data = dict(top)
    w.keyvals(top, ())
    for name in draw(st.lists(keys, max_size=3, unique=True)):
        if name in data:
            continue
        if draw(st.booleans()):  # an array of tables
            items = draw(st.lists(st.dictionaries(keys, leaf, max_size=3), min_size=1, max_size=3))
            data[name] = items
            for i, item in enumerate(items):
                w.emit(f"[[ {key_text(name, draw(st.integers(0, 2)))} ]]", (name,))
                w.where[(name, i)] = len(w.lines)
                w.keyvals(item, (name, i))
        else:  # a table, maybe as a sub-table header [name.sub]
            body = draw(st.dictionaries(keys, leaf, max_size=3))
            sub = draw(st.one_of(st.none(), bare_keys))
            if sub is None:
                data[name] = body
                w.emit(f"[{key_text(name, draw(st.integers(0, 2)))}]", (name,))
                w.keyvals(body, (name,))
            else:
                data[name] = {sub: body}
                w.emit(f"[{key_text(name, 2)}.{sub}]", (name,))
                w.where.setdefault((name, sub), len(w.lines))
                w.keyvals(body, (name, sub))
        w.emit("")
    return "\n".join(w.lines) + "\n", data, w.where


def paths_of(value, path=()):
    if isinstance(value, dict):
        for k, v in value.items():
            yield (*path, k)
            yield from paths_of(v, (*path, k))
    elif isinstance(value, list):
        for i, v in enumerate(value):
            yield (*path, i)
            yield from paths_of(v, (*path, i))


@settings(max_examples=examples(150), deadline=None)
@given(documents())
def test_every_path_tomllib_reports_is_located_on_the_line_it_was_written(doc):
    text, data, where = doc
    assert tomllib.loads(text) == data, text  # the writer wrote what it meant
    found = scan(text)
    assert found.complete, text
    for path in paths_of(data):
        assert found.lines.get(path) == where[path], (path, text)


@pytest.mark.parametrize(
    "text, path, line",
    [
        # multi-line basic string with an escaped quote and brackets: the next key's line
        ('a = """x \\" ]\n[b]\n"""\nb = 1\n', ("b",), 4),
        # multi-line literal string ending in quotes
        ("a = '''x\n[[c]]\n'''''\nd = 2\n", ("d",), 4),
        # escaped quote in a basic string, then a comment with a quote
        ('a = "x\\"=[" # "\nb.c = 3\n', ("b", "c"), 2),
        # dotted keys with spaces and a quoted part holding a dot
        ('[t]\nx . "y.z" . w = 1\n', ("t", "x", "y.z", "w"), 2),
        # an inline table spanning an array's lines
        ("p = [\n  {a = 1},\n  {a = 2, b = [\n   3]},\n]\n", ("p", 1, "b", 0), 4),
        # nested arrays of tables: the second variety of the first fruit
        ("[[f]]\n[[f.v]]\n[[f.v]]\nn = 1\n[[f]]\n[[f.v]]\n", ("f", 0, "v", 1, "n"), 4),
        ("[[f]]\n[[f.v]]\n[[f.v]]\nn = 1\n[[f]]\n[[f.v]]\n", ("f", 1, "v", 0), 6),
        # a date-time with a space, then a key
        ("t = 1979-05-27 07:32:00Z\nu = 1\n", ("u",), 2),
        # CRLF line ends
        ("a = 1\r\n[b]\r\nc = [\r\n 1,\r\n 2]\r\n", ("b", "c", 1), 5),
    ],
)
def test_tricky_constructs_are_located(text, path, line):
    tomllib.loads(text)
    assert scan(text).lines[path] == line


# ---------------------------------------------------------------- bounds before parsing


def test_a_2000_deep_array_is_refused_before_tomllib_naming_the_line():
    text = "name = 'x'\nseed = " + "[" * 2000 + "]" * 2000 + "\n"
    with pytest.raises(ScenarioError) as e:
        parse_scenario(text, "deep.toml")
    assert e.value.line == 2 and "nested more than 32 deep" in e.value.reason
    assert str(e.value).startswith("deep.toml:2: ")


def test_deep_inline_tables_and_dotted_keys_are_refused():
    with pytest.raises(BenchError, match=r"b\.toml:1: .*nested more than 32"):
        config.read_toml("a = " + "{b = " * 40 + "1" + "}" * 40, "b.toml", BenchError)
    with pytest.raises(BenchError, match=r"b\.toml:2: a dotted key of more than 32"):
        config.read_toml("x = 1\n" + ".".join(["k"] * 40) + " = 1\n", "b.toml", BenchError)


def test_a_10000_character_line_is_read_and_its_errors_located():
    text = "[[stops]]\nx_cm = 0\ny_cm = 0" + " " * 10_000 + "# long\nname = " + "1" * 5 + "\n"
    with pytest.raises(ScenarioError) as e:
        parse_scenario(text, "long.toml")
    assert e.value.line == 4 and e.value.path == "stops[0].name" and "must be a string" in e.value.reason


def test_huge_and_non_finite_numbers_are_range_errors_naming_the_field(tmp_path):
    stops = "\n[[stops]]\nx_cm = 0\ny_cm = 0\n"
    cases = [
        (f"seed = {'9' * 400}\n" + stops, "seed", 1, "got an integer of 400 digits"),
        ("seed = 1e308\n" + stops, "seed", 1, "got 1e+308"),
        (stops + f"heading_deg = {'1' * 400}\n", "stops[0].heading_deg", 5, "between -360 and 360"),
        (stops + "name = 1\n[sonar]\nnoise_cm = -inf\n", "stops[0].name", 5, "must be a string"),
        ("[sonar]\nnoise_cm = -inf\n" + stops, "sonar.noise_cm", 2, "must be a finite number between 0 and 100"),
    ]
    for text, path, line, why in cases:
        with pytest.raises(ScenarioError) as e:
            parse_scenario(text, "n.toml")
        assert (e.value.path, e.value.line) == (path, line) and why in e.value.reason, e.value
    # past tomllib's own limit (4300 digits: a ValueError naming no line) the scan refuses it
    with pytest.raises(ScenarioError, match=r"n\.toml:1: seed: a value of 5000 characters"):
        parse_scenario(f"seed = {'9' * 5000}\n" + stops, "n.toml")
    bench = tmp_path / "b.toml"
    bench.write_text("[faults.srf02]\ndrop = 0.1\ndelay_ms = 1e308\n")
    with pytest.raises(BenchError, match=r"b\.toml:3: faults\.srf02\.delay_ms: must be a number > 0 and <= 3600000"):
        load_bench(bench)
    with pytest.raises(
        FaultPlanError, match=r"x\.schedule\[0\]\.at_ms: must be a number between 0 and 10000000000, got 1e\+300"
    ):
        FaultPlan.from_dict({"schedule": [{"fault": "nak", "at_ms": 1e300}]}, "x")


def test_a_file_over_1_mib_is_refused_before_it_is_read(tmp_path):
    big = tmp_path / "big.toml"
    big.write_text("# " + "x" * MAX_FILE_BYTES + "\n")
    with pytest.raises(ScenarioError, match=r"big\.toml: .*at most 1048576 bytes"):
        load_scenario(big)
    with pytest.raises(BenchError, match=r"big\.toml: .*at most 1048576 bytes"):
        load_bench(big)


def test_every_file_kind_raises_one_error_family():
    assert all(
        issubclass(e, ConfigError) and issubclass(e, ValueError)
        for e in (ScenarioError, BenchError, FaultPlanError, RigError)
    )
    with pytest.raises(FaultPlanError, match=r"<fault plan>:3: faults\.srf02\.schedule\[0\]\.fault: must be one of"):
        plans_from_toml('[faults.srf02]\nschedule = [\n  {fault = "melt", at = 1},\n]\n')
    with pytest.raises(RigError, match=r"rig options: srf02_i2c\[0\]: must be an even 8-bit I2C address"):
        build_rig(VirtualClock(), None, options={"srf02_i2c": [0xE1]})
    with pytest.raises(RigError, match=r"rig options: colour: unknown field \(known: srf02_addresses"):
        build_rig(VirtualClock(), None, options={"colour": 1})


def test_scenario_device_tables_name_what_is_wrong():
    """[devices.NAME] holds the named part's settings (docs/world.md); anything else is refused
    with the file, line and field (they reach the devices: tests/test_scenario_checks.py)."""
    stops = BIG_ROOM + "\n[[stops]]\nx_cm = 0\ny_cm = 0\n"
    assert parse_scenario("[devices.srf02]\n" + stops).devices == {}  # an empty table says nothing
    sc = parse_scenario("[devices.cmps03]\nnoise_sigma_deg = 2.5\n[devices.srf02]\nbusy = 'echo'\n" + stops)
    assert sc.devices == {"cmps03": {"noise_sigma_deg": 2.5}, "srf02": {"busy": "echo"}}
    for text, path, line, why in (
        ("[devices.srf02]\nnoise_us = 3\n", "devices.srf02.noise_us", 2, "unknown field (known: temperature_c, busy)"),
        ("[devices.cmps3]\nnoise_sigma_deg = 3\n", "devices.cmps3", 1, "unknown field (known: cmps03, srf02"),
        ("[devices.cmps03]\nnoise_sigma_deg = -1\n", "devices.cmps03.noise_sigma_deg", 2, "between 0 and 180"),
        ("[devices.adns3080]\nmin_squal = 300\n", "devices.adns3080.min_squal", 2, "between 0 and 255"),
    ):
        with pytest.raises(ScenarioError) as e:
            parse_scenario(text + stops, "d.toml")
        assert (e.value.path, e.value.line) == (path, line) and why in e.value.reason, e.value


# ---------------------------------------------------------------- round trips: valid file -> model -> values

BIG_ROOM = "[[walls]]\nclosed = true\npoints = [[-1100, -1100], [1100, -1100], [1100, 1100], [-1100, 1100]]\n"
coords = st.integers(-1000, 1000)
angles = st.floats(-360, 360, allow_nan=False)


@settings(max_examples=examples(60), deadline=None)
@given(
    seed=st.integers(0, 2**63 - 1),
    north=angles,
    cone=st.floats(0, 90),
    rays=st.integers(1, 181),
    speed=st.floats(0.001, 1000),
    pts=st.lists(st.tuples(coords, coords), min_size=1, max_size=5, unique=True),
    name=text_values,
)
def test_a_valid_scenario_reads_back_its_values(seed, north, cone, rays, speed, pts, name):
    stop_lines = "".join(
        f"[[stops]]\nx_cm = {x}\ny_cm = {y}\n" + (f"speed_cm_s = {speed!r}\n" if i else "")
        for i, (x, y) in enumerate(pts)
    )
    text = (
        f"name = {json.dumps(name)}\nseed = {seed}\n{BIG_ROOM}\n[magnetic]\nnorth_deg = {north!r}\n"
        f"[sonar]\ncone_deg = {cone!r}\nrays = {rays}\n" + stop_lines
    )
    sc = parse_scenario(text)
    assert (sc.name, sc.seed, sc.sonar.cone_deg, sc.sonar.rays) == (name, seed, cone, rays)
    turn = (sc.north_deg - north) % 360.0
    assert 0.0 <= sc.north_deg < 360.0 and min(turn, 360.0 - turn) < 1e-9
    assert [(s.x_cm, s.y_cm) for s in sc.stops] == [(float(x), float(y)) for x, y in pts]
    assert [s.speed_cm_s for s in sc.stops] == [None] + [speed] * (len(pts) - 1)


@settings(max_examples=examples(60), deadline=None)
@given(
    mode=st.sampled_from(["serial", "i2c"]),
    data=st.data(),
    bus_hz=st.integers(1_000, 5_000_000),
    drop=st.floats(0, 1),
    delay_ms=st.floats(0.001, 3_600_000),
    at=st.integers(1, 2**63 - 1),
    seed=st.integers(0, 2**63 - 1),
)
def test_a_valid_bench_reads_back_its_values(mode, data, bus_hz, drop, delay_ms, at, seed):
    addr = st.integers(0, 15) if mode == "serial" else st.integers(0x70, 0x7F).map(lambda a: a << 1)
    # serial: the same address twice is allowed (they collide, as on a wire); I2C: one device an address
    addresses = data.draw(st.lists(addr, min_size=1, max_size=16, unique=mode == "i2c"))
    # the fault plan goes to the SRF02 as this mode builds it: the serial bus, or the first I2C ranger
    target, fault = ("srf02", "drop") if mode == "serial" else (f"srf02@{addresses[0]:#04x}", "nak")
    bench = resolve(
        check_bench(
            {
                "seed": seed,
                "srf02": {"mode": mode, "addresses": addresses},
                "i2c": {"bus_hz": bus_hz},
                "devices": {"tic": False},
                "faults": {target: {fault: drop, "delay_ms": delay_ms, "schedule": [{"fault": fault, "at": at}]}},
            }
        )
    )
    assert bench.seed == seed and bench.bus_hz == bus_hz and bench.options.tic is False
    got = bench.options.srf02_addresses if mode == "serial" else bench.options.srf02_i2c
    assert list(got) == addresses
    plan = bench.options.faults[target]
    assert plan.rate(fault) == drop and plan.delay_ns == round(delay_ms * 1_000_000)
    assert plan.schedule[0].at == at
