"""Bad inputs at the library level: one clear error before anything runs, naming what is wrong.

Experiments (stop time, output interval, a record that cannot fit), the numbers of .ssv
files and SSD bindings (file, parameter, value named), and the result readers (truncated
or junk .npz, empty, header-only, ragged or non-numeric CSV).  A hypothesis fuzz feeds the
SSD, SSV and CSV readers random bytes and well-formed XML with wrong types, names and
references: the only outcome besides a successful read is a project exception with a
one-line message, and nothing is written anywhere.
"""
from __future__ import annotations

import io
import os
import string
import warnings
import zipfile
from xml.sax.saxutils import quoteattr

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from deasense.cosim import ssp as sspfile
from deasense.cosim.recording import check_record, output_stride
from deasense.cosim.results import Result, ResultFileError, ResultFileWarning
from deasense.cosim.runner import CoSimulation, run_ssp
from deasense.cosim.ssp import ArchiveError
from deasense.cosim.system import run_system

SSV_NS = "http://ssp-standard.org/SSP1/SystemStructureParameterValues"
SSD_NS = "http://ssp-standard.org/SSP1/SystemStructureDescription"


@pytest.fixture(scope="module")
def sine(built):
    return built["ssp"] / "Sine0p5Hz.ssp"


@pytest.fixture
def no_tempfiles(tmp_path, monkeypatch):
    """TMPDIR of its own: a refusal must come before any temporary folder is made."""
    import tempfile
    tmp = tmp_path / "tmpdir"
    tmp.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(tmp))
    yield tmp
    assert not list(tmp.iterdir())


# ---- experiments ------------------------------------------------------------------------
@pytest.mark.parametrize("run", [run_ssp, run_system])
@pytest.mark.parametrize("stop,msg", [(float("inf"), "stop time inf is not a finite number"),
                                      (float("nan"), "stop time nan is not a finite number"),
                                      ("abc", "stop time 'abc' is not a number"),
                                      (-1.0, "must be after the start time"),
                                      (1e12, "more than the 2.81e+14 a run can count exactly"),
                                      (1e9, "would not fit in memory")])
def test_stop_times_refused_in_one_line_before_anything_runs(sine, run, stop, msg,
                                                             no_tempfiles):
    with pytest.raises(ValueError) as info:
        run(sine, stop_time=stop)
    assert msg in str(info.value) and "\n" not in str(info.value)


def test_a_record_that_cannot_fit_names_the_alternatives(sine, no_tempfiles):
    with pytest.raises(ValueError) as info:
        run_system(sine, stop_time=1e9)
    text = str(info.value)
    assert "--stream" in text and "--output-interval" in text and " PB)" in text
    # the same run thinned to one row every 1000 s fits; streamed, it must fit on the disk
    check_record(int(1e9 / 5e-5), int(1e3 / 5e-5), 20)
    with pytest.raises(ValueError, match="would not fit on the disk"):
        check_record(int(1e9 / 5e-5), 1, 20, stream_to=no_tempfiles / "x.f64")
    # sized against the memory given: 8 bytes per value
    check_record(999, 1, 10, memory=int(1000 * 10 * 8 / 0.8) + 1)
    with pytest.raises(ValueError, match="would not fit in memory"):
        check_record(1000, 1, 10, memory=int(1001 * 10 * 8 / 0.8) - 1)


@pytest.mark.parametrize("dt", [float("inf"), float("nan"), "abc", 1e300])
def test_output_intervals_refused_in_one_line(dt):
    with pytest.raises(ValueError, match="output interval") as info:
        output_stride(5e-5, dt)
    assert "\n" not in str(info.value)


def test_parameters_that_are_not_numbers_are_named(sine, no_tempfiles):
    for run in (run_ssp, run_system):
        with pytest.raises(ValueError, match="amplifier.seed: nan is not a finite number"):
            run(sine, stop_time=0.01, parameters={"amplifier.seed": float("nan")})
    with pytest.raises(ValueError, match=r"amplifier\.seed: 'abc' is not a number"):
        run_ssp(sine, stop_time=0.01, parameters={"amplifier.seed": "abc"})


# ---- .ssv and SSD numbers -----------------------------------------------------------------
def _ssv(*parameters) -> bytes:
    body = "".join(f'<ssv:Parameter name={quoteattr(n)}><ssv:{t} value={quoteattr(v)}/>'
                   f'</ssv:Parameter>' for n, t, v in parameters)
    return (f'<?xml version="1.0"?><ssv:ParameterSet xmlns:ssv="{SSV_NS}" version="1.0" '
            f'name="x"><ssv:Parameters>{body}</ssv:Parameters></ssv:ParameterSet>').encode()


@pytest.mark.parametrize("typ,value,msg", [
    ("Real", "abc", "parameter 'amplifier.v_low' (Real): 'abc' is not a number"),
    ("Real", "nan", "parameter 'amplifier.v_low' (Real): 'nan' is not a finite number"),
    ("Integer", "1.5", "parameter 'amplifier.v_low' (Integer): '1.5' is not a whole number"),
    ("Boolean", "maybe", "parameter 'amplifier.v_low' (Boolean): 'maybe' is not true, false")])
def test_an_ssv_number_is_named_by_file_parameter_and_value(tmp_path, sine, typ, value, msg):
    path = tmp_path / "bad.ssv"
    path.write_bytes(_ssv(("amplifier.v_low", typ, value)))
    with pytest.raises(ArchiveError) as info:
        run_system(sine, stop_time=0.01, parameter_set=path)
    assert str(info.value) == f"{path}: {msg}" + (", 1 or 0" if typ == "Boolean" else "")


def test_an_ssd_binding_and_experiment_are_named(tmp_path, built):
    text = (built["ssp"] / "src" / "DEASelfSensing.ssd").read_bytes()
    bad = text.replace(b'stopTime="', b'stopTime="x', 1)
    with pytest.raises(ArchiveError, match=r"DefaultExperiment stopTime: 'x[\d.]+' is not a number"):
        sspfile.parse_ssd(bad, where="DEASelfSensing.ssd")
    # a bound value of the SSD itself (inline) and through a source .ssv
    structure = sspfile.parse_ssd(text, lambda rel: (built["ssp"] / "src" / rel).read_bytes())
    comp, var = next((c, v) for c, comp in structure.components.items()
                     for v in comp.parameters)
    assert structure.components[comp].parameters[var] is not None
    inline = sspfile.parameter_set_element("p", {var: 1.0})
    xml = sspfile.to_bytes(inline).replace(b'value="1.0"', b'value="abc"')
    with pytest.raises(ArchiveError, match=rf"binding.ssv: parameter '{var}' \(Real\): 'abc'"):
        sspfile.read_ssv(xml, where="binding.ssv")


def test_connections_to_missing_components_or_connectors_are_refused(built):
    text = (built["ssp"] / "src" / "DEASelfSensing.ssd").read_bytes()
    with pytest.raises(ArchiveError, match="no component 'amplifierX'"):
        sspfile.parse_ssd(text.replace(b'startElement="amplifier"', b'startElement="amplifierX"', 1))
    with pytest.raises(ArchiveError, match="has no connector 'v_outX'"):
        sspfile.parse_ssd(text.replace(b'startConnector="v_out"', b'startConnector="v_outX"', 1))


# ---- result readers -------------------------------------------------------------------------
@pytest.fixture(scope="module")
def saved(sine, tmp_path_factory):
    folder = tmp_path_factory.mktemp("saved")
    r = run_system(sine, stop_time=0.02)
    r.save_npz(folder / "r.npz")
    r.save_csv(folder / "r.csv")
    return folder, r


def test_truncated_and_junk_npz_are_one_clear_error(saved, tmp_path):
    folder, _ = saved
    data = (folder / "r.npz").read_bytes()
    cases = {"truncated.npz": data[:len(data) // 2], "head.npz": data[:206],
             "junk.npz": os.urandom(5000), "empty.npz": b""}
    buf = io.BytesIO()
    np.savez(buf, time=np.array([object()], dtype=object))
    cases["pickled.npz"] = buf.getvalue()
    buf = io.BytesIO()
    np.savez(buf, other=np.zeros(3))
    cases["foreign.npz"] = buf.getvalue()
    for name, content in cases.items():
        (tmp_path / name).write_bytes(content)
        with pytest.raises(ResultFileError) as info:
            Result.load(tmp_path / name)
        text = str(info.value)
        assert text.startswith(f"{tmp_path / name}: ") and "\n" not in text, text
    with pytest.raises(ResultFileError, match="no such file"):
        Result.load(tmp_path / "missing.npz")
    with pytest.raises(ResultFileError, match="not a result file"):
        Result.load(tmp_path / "r.txt")


def test_csv_empty_header_only_ragged_and_bad_cells(saved, tmp_path):
    folder, r = saved
    text = (folder / "r.csv").read_text()
    header, first, second = text.splitlines()[:3]
    cases = {"empty.csv": ("", "empty"), "header.csv": (header + "\n", "a header but no rows"),
             "noheader.csv": (first + "\n", "not a header"),
             "ragged.csv": (f"{header}\n{first}\n1,2\n{second}\n", "line 3 has 2 cells")}
    for name, (content, msg) in cases.items():
        (tmp_path / name).write_text(content)
        with pytest.raises(ResultFileError, match=msg) as info:
            Result.load(tmp_path / name)
        assert "\n" not in str(info.value)
    # non-numeric and NaN cells: read as NaN, counted in one warning
    cells = first.split(",")
    cells[2], cells[3] = "abc", "nan"
    (tmp_path / "cells.csv").write_text(f"{header}\n{','.join(cells)}\n{second}\n")
    with pytest.warns(ResultFileWarning, match=r"2 cell\(s\) are not numbers.*line 2, column") as w:
        back = Result.load(tmp_path / "cells.csv")
    assert len(w) == 1 and np.isnan(back[r.names[1]][0]) and np.isnan(back[r.names[2]][0])
    assert back[r.names[0]][1] == r[r.names[0]][1]
    # a last line cut by a kill is dropped with a warning, the rows before it kept
    (tmp_path / "cut.csv").write_text(f"{header}\n{first}\n{second[:7]}")
    with pytest.warns(ResultFileWarning, match="last line is incomplete"):
        back = Result.load(tmp_path / "cut.csv")
    assert len(back.time) == 1 and back.meta["complete"] is False


# ---- fuzz ----------------------------------------------------------------------------------
FUZZ = settings(max_examples=150, deadline=None,
                suppress_health_check=[HealthCheck.function_scoped_fixture])
names = st.text(alphabet=string.ascii_letters + "._ -/\\<>&\"'" + "\u00e9\x01", max_size=12)
values = st.one_of(st.text(max_size=12), st.floats(allow_nan=True).map(repr),
                   st.integers().map(str), st.sampled_from(["", "1e999", "-0", "true", "0x10"]))
types = st.sampled_from(["Real", "Integer", "Boolean", "String", "Enumeration", "Binary", "Foo"])


def _one_line_project_error(func, *args, **kwargs):
    """func succeeds, or raises a project exception (ValueError subclass) with one line."""
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", ResultFileWarning)
            return func(*args, **kwargs)
    except (ArchiveError, ResultFileError) as exc:
        assert "\n" not in str(exc) and str(exc), repr(exc)


@FUZZ
@given(st.binary(max_size=400))
def test_fuzz_random_bytes_into_the_ssv_and_ssd_readers(data):
    _one_line_project_error(sspfile.read_ssv, data, where="fuzz.ssv")
    _one_line_project_error(sspfile.parse_ssd, data, where="fuzz.ssd")


@FUZZ
@given(st.lists(st.tuples(names, types, values), max_size=5))
def test_fuzz_well_formed_ssv_with_wrong_types_and_names(parameters):
    result = _one_line_project_error(sspfile.read_ssv, _ssv(*parameters), where="fuzz.ssv")
    if result is not None:        # what was accepted is what was written
        for n, t, v in parameters:
            if t == "Real":
                assert result[n] == float(v)


@FUZZ
@given(components=st.lists(st.tuples(names, st.lists(names, max_size=2)), max_size=3),
       connections=st.lists(st.tuples(names, names, names, names), max_size=3),
       times=st.tuples(values, values, values),
       binding=st.lists(st.tuples(names, types, values), max_size=2))
def test_fuzz_well_formed_ssd_with_wrong_references_and_numbers(components, connections, times,
                                                                binding):
    comps = "".join(
        f'<ssd:Component name={quoteattr(n)} source="resources/x.fmu"><ssd:Connectors>'
        + "".join(f'<ssd:Connector name={quoteattr(c)} kind="input"><ssc:Real/></ssd:Connector>'
                  for c in cons)
        + '</ssd:Connectors><ssd:ParameterBindings><ssd:ParameterBinding><ssd:ParameterValues>'
        + _ssv(*binding).split(b"?>", 1)[1].decode()
        + '</ssd:ParameterValues></ssd:ParameterBinding></ssd:ParameterBindings></ssd:Component>'
        for n, cons in components)
    conns = "".join(f'<ssd:Connection startElement={quoteattr(a)} startConnector={quoteattr(b)} '
                    f'endElement={quoteattr(c)} endConnector={quoteattr(d)}/>'
                    for a, b, c, d in connections)
    start, stop, step = times
    text = (f'<ssd:SystemStructureDescription xmlns:ssd="{SSD_NS}" '
            f'xmlns:ssc="http://ssp-standard.org/SSP1/SystemStructureCommon" '
            f'xmlns:osp="http://opensimulationplatform.com/SSP/OSPAnnotations" version="1.0" '
            f'name="f"><ssd:System name="s"><ssd:Elements>{comps}</ssd:Elements>'
            f'<ssd:Connections>{conns}</ssd:Connections></ssd:System>'
            f'<ssd:DefaultExperiment startTime={quoteattr(start)} stopTime={quoteattr(stop)}>'
            f'<ssd:Annotations><ssc:Annotation type="com.opensimulationplatform"><osp:Algorithm>'
            f'<osp:FixedStepAlgorithm baseStepSize={quoteattr(step)}/></osp:Algorithm>'
            f'</ssc:Annotation></ssd:Annotations></ssd:DefaultExperiment>'
            f'</ssd:SystemStructureDescription>').encode()
    structure = _one_line_project_error(sspfile.parse_ssd, text, where="fuzz.ssd")
    if structure is not None:
        for a, _, b, _ in structure.connections:
            assert a in structure.components and b in structure.components
        assert np.isfinite(structure.experiment.start_time)


@FUZZ
@given(header=st.sampled_from(["time,a,b", "time,a", "a,b", "", "time,,b", "time,a,a"]),
       rows=st.lists(st.lists(st.one_of(st.floats(allow_nan=True).map(repr),
                                        st.sampled_from(["", "x", "1e999", " 2 ", "#"])),
                              max_size=4), max_size=4),
       tail=st.binary(max_size=30))
def test_fuzz_csv_reader(tmp_path_factory, header, rows, tail):
    folder = tmp_path_factory.mktemp("csv")
    path = folder / "f.csv"
    path.write_bytes((header + "\n" + "\n".join(",".join(r) for r in rows)).encode() + tail)
    before = sorted(os.listdir(folder))
    r = _one_line_project_error(Result.load, path)
    if r is not None:
        assert r.names == header.split(",")[1:] and len(r.time) >= 1
    assert sorted(os.listdir(folder)) == before          # a reader writes nothing


@FUZZ
@given(st.binary(max_size=600))
def test_fuzz_npz_reader(tmp_path_factory, data):
    path = tmp_path_factory.mktemp("npz") / "f.npz"
    zipped = io.BytesIO()
    with zipfile.ZipFile(zipped, "w") as z:       # a zip with junk members too
        z.writestr("time.npy", data)
    for content in (data, zipped.getvalue()):
        path.write_bytes(content)
        _one_line_project_error(Result.load, path)


def test_a_bare_ssd_given_to_the_runner_is_refused_clearly(built, no_tempfiles):
    with pytest.raises(ValueError, match="not an .ssp archive"):
        CoSimulation(built["ssp"] / "src" / "DEASelfSensing.ssd")
