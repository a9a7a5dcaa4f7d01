"""Untrusted .ssp archives: every master refuses a crafted one with a one-line ArchiveError,
writes nothing outside its temporary folder and leaves nothing behind.

Crafted from the built ssp/DEASelfSensing.ssp: traversal in a component name and in an
FMU or .ssv source, an absolute source, a missing FMU, a truncated zip, a member that
unpacks beyond the size limit (the limit lowered for the test), an FMU with a huge member,
and an SSD that does not validate against the SSP schema.
"""
from __future__ import annotations

import io
import os
import tempfile
import zipfile

import pytest

from deasense.cosim import ssp as sspfile
from deasense.cosim.ssp import ArchiveError

SSD = sspfile.SSD_NAME


def _members(path):
    with zipfile.ZipFile(path) as z:
        return {n: z.read(n) for n in z.namelist()}


def _write(path, members):
    with zipfile.ZipFile(path, "w") as z:      # stored: fast; padding deflated (~1/1000)
        for n, data in members.items():
            z.writestr(n, data, zipfile.ZIP_DEFLATED if n.endswith(".bin") else zipfile.ZIP_STORED)
    return path


def _edit_ssd(members, old, new, count=-1):
    text = members[SSD].decode()
    assert old in text, old
    members[SSD] = text.replace(old, new, count).encode()
    return members


def _huge_fmu(fmu_bytes, size):
    """The FMU with one extra member of ``size`` zero bytes (compresses to ~1/1000)."""
    buf = io.BytesIO()
    with zipfile.ZipFile(io.BytesIO(fmu_bytes)) as src, \
            zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as dst:
        for n in src.namelist():
            dst.writestr(n, src.read(n))
        dst.writestr("resources/padding.bin", b"\0" * size)
    return buf.getvalue()


def craft(kind, base, out):
    m = _members(base)
    if kind == "component_name":
        # the name is also the end of connections; every occurrence is replaced
        m = _edit_ssd(m, '"estimator"', '"../../escaped/estimator"')
    elif kind == "fmu_source":
        m["../../escaped/x.fmu"] = m.pop("resources/SelfSensingEstimator.fmu")
        m = _edit_ssd(m, 'source="resources/SelfSensingEstimator.fmu"',
                      'source="../../escaped/x.fmu"')
    elif kind == "absolute_source":
        m = _edit_ssd(m, 'source="resources/SelfSensingEstimator.fmu"',
                      'source="/tmp/SelfSensingEstimator.fmu"')
    elif kind == "binding_source":
        m["../escaped.ssv"] = b"<x/>"
        m = _edit_ssd(m, "<ssd:ParameterBinding>", '<ssd:ParameterBinding source="../escaped.ssv">', 1)
    elif kind == "missing_fmu":
        del m["resources/SelfSensingEstimator.fmu"]
    elif kind == "huge_member":
        m["resources/padding.bin"] = b"\0" * (3 * 2**20)
    elif kind == "huge_fmu_member":
        m["resources/SelfSensingEstimator.fmu"] = _huge_fmu(m["resources/SelfSensingEstimator.fmu"],
                                                            3 * 2**20)
    elif kind == "invalid_ssd":
        m = _edit_ssd(m, "<ssd:Elements>", "<ssd:Elements><ssd:Bogus/>", 1)
    elif kind == "truncated":
        data = _write(out, m).read_bytes()
        out.write_bytes(data[: len(data) // 2])
        return out
    else:
        raise AssertionError(kind)
    return _write(out, m)


KINDS = ["component_name", "fmu_source", "absolute_source", "binding_source", "missing_fmu",
         "huge_member", "huge_fmu_member", "invalid_ssd", "truncated"]
MESSAGES = {"component_name": "not a plain name", "fmu_source": "leaves the archive",
            "absolute_source": "leaves the archive", "binding_source": "leaves the archive",
            "missing_fmu": "not in the archive", "huge_member": "above the limit",
            "huge_fmu_member": "above the limit", "invalid_ssd": "does not validate",
            "truncated": "not a readable zip"}


def _masters():
    from deasense.cosim.runner import run_ssp
    from deasense.cosim.system import run_system
    out = {"runner": lambda p: run_ssp(p, stop_time=0.001),
           "cores": lambda p: run_system(p, stop_time=0.001)}
    try:
        from deasense.cosim.libcosim_host import run_libcosim
        import libcosimpy  # noqa: F401
        out["libcosim"] = lambda p: run_libcosim(p, stop_time=0.001)
    except ImportError:
        pass

    def stock(p):
        from deasense.cosim.stock import run_stock
        ssv = p.with_suffix(".ssv")
        return run_stock(p, 0.001, 5e-5, ssv)
    out["stock"] = stock
    return out


def _tree(root):
    return sorted(os.path.relpath(os.path.join(d, f), root)
                  for d, _, files in os.walk(root) for f in files + [""])


@pytest.fixture
def sandbox(tmp_path, monkeypatch):
    """A private temp folder and working directory inside tmp_path; the size limits lowered
    to 1 MiB per member (our FMUs are 0.75 MB) so a 3 MiB member is 'huge'."""
    tmp = tmp_path / "tmp"
    work = tmp_path / "deep" / "er" / "work"
    tmp.mkdir()
    work.mkdir(parents=True)
    monkeypatch.setattr(tempfile, "tempdir", str(tmp))
    monkeypatch.setenv("TMPDIR", str(tmp))
    monkeypatch.chdir(work)
    monkeypatch.setattr(sspfile, "MAX_MEMBER_BYTES", 2**20)
    return tmp_path


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("master", ["runner", "cores", "libcosim", "stock"])
def test_crafted_archive_is_refused_cleanly(built, sandbox, kind, master):
    masters = _masters()
    if master not in masters:
        pytest.skip(f"{master} not installed")
    path = craft(kind, built["ssp"] / "DEASelfSensing.ssp", sandbox / "deep" / "crafted.ssp")
    (sandbox / "deep" / "crafted.ssv").write_bytes((built["ssp"] / "DEASelfSensing.ssv").read_bytes())
    before = _tree(sandbox)
    with pytest.raises(ArchiveError) as exc:
        masters[master](path)
    text = str(exc.value)
    assert "\n" not in text and MESSAGES[kind] in text, text
    assert _tree(sandbox) == before, "files written or left behind"
    assert not os.listdir(sandbox / "tmp")


def test_the_shipped_archives_pass_the_rules(built):
    for p in sorted(built["ssp"].glob("*.ssp")):
        s = sspfile.read_ssp(p)
        if "actuator" in s.components:  # the three cores inside one FMU, against a load
            assert set(s.components) == {"actuator", "load"}
            continue
        assert {"amplifier", "plant", "estimator"} <= set(s.components) <= \
            {"amplifier", "plant", "estimator", "controller"}


def test_safe_extract_refuses_traversal_inside_an_fmu(tmp_path):
    """zipfile.extractall would silently rename '../x'; safe_extract refuses the FMU."""
    evil = tmp_path / "evil.fmu"
    with zipfile.ZipFile(evil, "w") as z:
        z.writestr("modelDescription.xml", "<x/>")
        z.writestr("../outside.txt", "x")
    with pytest.raises(ArchiveError, match="leaves the archive"):
        sspfile.safe_extract(evil, tmp_path / "out")
    assert not (tmp_path / "outside.txt").exists()
