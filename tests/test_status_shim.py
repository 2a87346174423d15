"""The FMI status shim (fmu_src/flapcosim/slaves/fmi2_status_shim.c, flapcosim.slaves.status_shim).

In front of a recording fake library: every call is forwarded with its arguments and
status; only a discarded doStep and a flagged exitInitializationMode change status.
In front of a real pythonfmu FMU: the install step, and a resource URI with %20.
"""
from __future__ import annotations

import ctypes
import subprocess
import zipfile
from pathlib import Path

import pytest
from fmpy import extract
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import FMU2Slave, fmi2CallbackFunctions, fmi2CallbackLoggerTYPE
from fmpy.validation import validate_fmu

from flapcosim.slaves.build_structure_fmus import build_python_fmu, fmi2_header_dir
from flapcosim.slaves.status_shim import STATUS_FILE, compile_status_shim, install_status_shim
from flapcosim.structure.fmu_slave import VR_ERROR_FLAG

OK, WARNING, DISCARD, ERROR, FATAL, PENDING = range(6)
INNER_COMPONENT = 0x5EED

# A stand-in for pythonfmu's library: records the last call and returns a chosen status.
FAKE_INNER = r"""
#include <string.h>
#include "fmi2Functions.h"
int fake_status = 0, fake_flag = 0;
unsigned fake_flag_vr_seen = 0xFFFFFFFFu;
const char *fake_last = "";
char fake_uri[1024];
double fake_real_status = 0.0;
static fmi2Component COMP = (fmi2Component)0x5EED;
#define REC(name) fake_last = #name; if (c != COMP) return fmi2Fatal; return (fmi2Status)fake_status;
fmi2Component fmi2Instantiate(fmi2String n, fmi2Type t, fmi2String g, fmi2String uri,
                              const fmi2CallbackFunctions *f, fmi2Boolean v, fmi2Boolean l) {
    (void)n; (void)t; (void)g; (void)f; (void)v; (void)l;
    fake_last = "Instantiate"; strncpy(fake_uri, uri, sizeof fake_uri - 1); return COMP;
}
void fmi2FreeInstance(fmi2Component c) { (void)c; fake_last = "FreeInstance"; }
fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean o, size_t n, const fmi2String s[]) { (void)o; (void)n; (void)s; REC(SetDebugLogging) }
fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean a, fmi2Real b, fmi2Real d, fmi2Boolean e, fmi2Real f) { (void)a; (void)b; (void)d; (void)e; (void)f; REC(SetupExperiment) }
fmi2Status fmi2EnterInitializationMode(fmi2Component c) { REC(EnterInitializationMode) }
fmi2Status fmi2ExitInitializationMode(fmi2Component c) { REC(ExitInitializationMode) }
fmi2Status fmi2Terminate(fmi2Component c) { REC(Terminate) }
fmi2Status fmi2Reset(fmi2Component c) { REC(Reset) }
fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference r[], size_t n, fmi2Real v[]) { (void)r; (void)n; (void)v; REC(GetReal) }
fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference r[], size_t n, fmi2Integer v[]) {
    if (n == 1) { fake_flag_vr_seen = r[0]; v[0] = fake_flag; }
    fake_last = "GetInteger"; return c == COMP ? fmi2OK : fmi2Fatal;
}
fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference r[], size_t n, fmi2Boolean v[]) { (void)r; (void)n; (void)v; REC(GetBoolean) }
fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference r[], size_t n, fmi2String v[]) { (void)r; (void)n; (void)v; REC(GetString) }
fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference r[], size_t n, const fmi2Real v[]) { (void)r; (void)n; (void)v; REC(SetReal) }
fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference r[], size_t n, const fmi2Integer v[]) { (void)r; (void)n; (void)v; REC(SetInteger) }
fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference r[], size_t n, const fmi2Boolean v[]) { (void)r; (void)n; (void)v; REC(SetBoolean) }
fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference r[], size_t n, const fmi2String v[]) { (void)r; (void)n; (void)v; REC(SetString) }
fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *s) { (void)s; REC(GetFMUstate) }
fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate s) { (void)s; REC(SetFMUstate) }
fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *s) { (void)s; REC(FreeFMUstate) }
fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate s, size_t *z) { (void)s; (void)z; REC(SerializedFMUstateSize) }
fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate s, fmi2Byte b[], size_t z) { (void)s; (void)b; (void)z; REC(SerializeFMUstate) }
fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte b[], size_t z, fmi2FMUstate *s) { (void)s; (void)b; (void)z; REC(DeSerializeFMUstate) }
fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference a[], size_t b, const fmi2ValueReference d[], size_t e, const fmi2Real f[], fmi2Real g[]) { (void)a; (void)b; (void)d; (void)e; (void)f; (void)g; REC(GetDirectionalDerivative) }
fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference r[], size_t n, const fmi2Integer o[], const fmi2Real v[]) { (void)r; (void)n; (void)o; (void)v; REC(SetRealInputDerivatives) }
fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference r[], size_t n, const fmi2Integer o[], fmi2Real v[]) { (void)r; (void)n; (void)o; (void)v; REC(GetRealOutputDerivatives) }
fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean p) { (void)t; (void)h; (void)p; REC(DoStep) }
fmi2Status fmi2CancelStep(fmi2Component c) { REC(CancelStep) }
fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind k, fmi2Status *v) { (void)k; (void)v; REC(GetStatus) }
fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind k, fmi2Real *v) { (void)k; *v = fake_real_status; REC(GetRealStatus) }
fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind k, fmi2Integer *v) { (void)k; (void)v; REC(GetIntegerStatus) }
fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind k, fmi2Boolean *v) { (void)k; (void)v; REC(GetBooleanStatus) }
fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind k, fmi2String *v) { (void)k; (void)v; REC(GetStringStatus) }
void fake_reset(void) { fake_last = ""; }
const char *fmi2GetTypesPlatform(void) { return "inner"; }
const char *fmi2GetVersion(void) { return "inner"; }
"""

# Calls whose status must pass through untouched, with ctypes arguments after the component.
_NULL = ctypes.c_void_p()
PASS_THROUGH = {
    "SetDebugLogging": (0, ctypes.c_size_t(0), _NULL),
    "SetupExperiment": (0, ctypes.c_double(0), ctypes.c_double(0), 0, ctypes.c_double(1)),
    "EnterInitializationMode": (),
    "Terminate": (),
    "Reset": (),
    "GetReal": (_NULL, ctypes.c_size_t(0), _NULL),
    "SetReal": (_NULL, ctypes.c_size_t(0), _NULL),
    "GetBoolean": (_NULL, ctypes.c_size_t(0), _NULL),
    "SetInteger": (_NULL, ctypes.c_size_t(0), _NULL),
    "GetString": (_NULL, ctypes.c_size_t(0), _NULL),
    "SetString": (_NULL, ctypes.c_size_t(0), _NULL),
    "GetFMUstate": (_NULL,),
    "SetFMUstate": (_NULL,),
    "FreeFMUstate": (_NULL,),
    "SerializedFMUstateSize": (_NULL, _NULL),
    "SerializeFMUstate": (_NULL, _NULL, ctypes.c_size_t(0)),
    "DeSerializeFMUstate": (_NULL, ctypes.c_size_t(0), _NULL),
    "GetDirectionalDerivative": (_NULL, ctypes.c_size_t(0), _NULL, ctypes.c_size_t(0), _NULL, _NULL),
    "SetRealInputDerivatives": (_NULL, ctypes.c_size_t(0), _NULL, _NULL),
    "GetRealOutputDerivatives": (_NULL, ctypes.c_size_t(0), _NULL, _NULL),
    "CancelStep": (),
    "GetStatus": (0, _NULL),
    "GetIntegerStatus": (0, _NULL),
    "GetBooleanStatus": (0, _NULL),
    "GetStringStatus": (0, _NULL),
}


class Fake:
    """The shim (lib) in front of the fake inner library (ctl), in one folder."""

    def __init__(self, folder: Path) -> None:
        folder.mkdir(parents=True)
        source = folder / "fake_inner.c"
        source.write_text(FAKE_INNER)
        inner = folder / "fake_pythonfmu.so"
        subprocess.run(["gcc", "-shared", "-fPIC", "-O1", f"-I{fmi2_header_dir()}", str(source), "-o", str(inner)],
                       check=True, capture_output=True)
        compile_status_shim(folder / "fake.so")
        self.resources = folder / "res dir"
        self.resources.mkdir()
        self.lib = ctypes.CDLL(str(folder / "fake.so"))
        self.ctl = ctypes.CDLL(str(inner))  # same path: the very library the shim loaded
        self.lib.fmi2Instantiate.restype = ctypes.c_void_p
        self.lib.fmi2Instantiate.argtypes = [ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_char_p,
                                             ctypes.c_void_p, ctypes.c_int, ctypes.c_int]
        self.lib.fmi2DoStep.argtypes = [ctypes.c_void_p, ctypes.c_double, ctypes.c_double, ctypes.c_int]
        self.lib.fmi2GetTypesPlatform.restype = self.lib.fmi2GetVersion.restype = ctypes.c_char_p
        self.messages: list[tuple[int, str]] = []
        self._logger = fmi2CallbackLoggerTYPE(lambda env, name, status, cat, msg: self.messages.append((status, msg.decode())))
        self.callbacks = fmi2CallbackFunctions()
        self.callbacks.logger = self._logger
        from fmpy.logging import addLoggerProxy

        addLoggerProxy(ctypes.byref(self.callbacks))  # formats the printf-style message

    def int_var(self, name: str) -> ctypes.c_int:
        return ctypes.c_int.in_dll(self.ctl, name)

    def last(self) -> str:
        return ctypes.c_char_p.in_dll(self.ctl, "fake_last").value.decode()

    def instantiate(self, uri: str | None) -> int | None:
        return self.lib.fmi2Instantiate(b"fake", 1, b"{guid}", None if uri is None else uri.encode(),
                                        ctypes.cast(ctypes.byref(self.callbacks), ctypes.c_void_p), 0, 1)

    def write_status(self, text: str) -> None:
        (self.resources / STATUS_FILE).write_text(text)


@pytest.fixture(scope="module")
def fake(tmp_path_factory) -> Fake:
    f = Fake(tmp_path_factory.mktemp("shim") / "lib")
    f.write_status("# comment\nerror_flag_vr = 77\n")
    assert f.instantiate(f.resources.as_uri()) == INNER_COMPONENT
    return f


def test_version_and_platform_answered_by_the_shim(fake):
    assert fake.lib.fmi2GetVersion() == b"2.0"
    assert fake.lib.fmi2GetTypesPlatform() == b"default"


@pytest.mark.parametrize("status", [OK, WARNING, DISCARD, ERROR, FATAL, PENDING])
@pytest.mark.parametrize("name", sorted(PASS_THROUGH))
def test_other_calls_pass_through_with_their_status(fake, name, status):
    fake.int_var("fake_status").value = status
    # the fake answers fmi2Fatal unless it receives its own component pointer
    assert getattr(fake.lib, f"fmi2{name}")(ctypes.c_void_p(INNER_COMPONENT), *PASS_THROUGH[name]) == status
    assert fake.last() == name


def test_free_instance_passes_through(fake):
    fake.ctl.fake_reset()
    fake.lib.fmi2FreeInstance(ctypes.c_void_p(INNER_COMPONENT))
    assert fake.last() == "FreeInstance"


def test_real_status_value_passes_through(fake):
    ctypes.c_double.in_dll(fake.ctl, "fake_real_status").value = 0.125
    fake.int_var("fake_status").value = OK
    value = ctypes.c_double()
    assert fake.lib.fmi2GetRealStatus(ctypes.c_void_p(INNER_COMPONENT), 2, ctypes.byref(value)) == OK
    assert value.value == 0.125


@pytest.mark.parametrize("inner, outer", [(OK, OK), (WARNING, WARNING), (DISCARD, ERROR), (ERROR, ERROR),
                                          (FATAL, FATAL), (PENDING, PENDING)])
def test_do_step_discard_becomes_error(fake, inner, outer):
    fake.int_var("fake_status").value = inner
    assert fake.lib.fmi2DoStep(INNER_COMPONENT, 0.0, 0.01, 0) == outer
    assert fake.last() == "DoStep"


@pytest.mark.parametrize("inner, flag, outer", [(OK, 0, OK), (WARNING, 0, WARNING), (OK, 1, ERROR),
                                                (WARNING, 1, ERROR), (ERROR, 0, ERROR), (FATAL, 1, FATAL)])
def test_exit_initialization_reads_the_error_flag(fake, inner, flag, outer):
    fake.int_var("fake_status").value = inner
    fake.int_var("fake_flag").value = flag
    fake.int_var("fake_flag_vr_seen").value = -1
    assert fake.lib.fmi2ExitInitializationMode(ctypes.c_void_p(INNER_COMPONENT)) == outer
    if inner in (OK, WARNING):
        assert ctypes.c_uint.in_dll(fake.ctl, "fake_flag_vr_seen").value == 77


@pytest.mark.parametrize("form", ["file:///{p}", "file:/{p}", "file://localhost/{p}"])
def test_resource_uri_forms_and_percent_decoding(fake, form):
    fake.write_status("error_flag_vr=5\n")
    path = str(fake.resources).lstrip("/").replace(" ", "%20")
    uri = form.format(p=path)
    assert fake.instantiate(uri) == INNER_COMPONENT
    assert (ctypes.c_char * 1024).in_dll(fake.ctl, "fake_uri").value.decode() == uri  # forwarded unchanged
    fake.int_var("fake_status").value = OK
    fake.int_var("fake_flag").value = 1
    assert fake.lib.fmi2ExitInitializationMode(ctypes.c_void_p(INNER_COMPONENT)) == ERROR
    assert ctypes.c_uint.in_dll(fake.ctl, "fake_flag_vr_seen").value == 5
    fake.write_status("error_flag_vr = 77\n")


@pytest.mark.parametrize("uri, status_text, words", [
    ("{good}", None, "cannot read"),
    ("{good}", "error_flag_vr = twelve\n", "no valid line"),
    ("http://example.org/res", "error_flag_vr = 1\n", "not a local file URI"),
    ("file:///{p}%2", "error_flag_vr = 1\n", "not a local file URI"),
    (None, "error_flag_vr = 1\n", "(null)"),
])
def test_unreadable_status_file_refuses_instantiation(fake, uri, status_text, words):
    status_file = fake.resources / STATUS_FILE
    status_file.unlink(missing_ok=True)
    if status_text is not None:
        fake.write_status(status_text)
    fake.messages.clear()
    fake.ctl.fake_reset()
    if uri is not None:
        uri = uri.format(good=fake.resources.as_uri(), p=str(fake.resources).lstrip("/"))
    assert fake.instantiate(uri) is None
    assert fake.last() == ""  # the inner library was not asked to instantiate
    assert len(fake.messages) == 1 and fake.messages[0][0] == ERROR and words in fake.messages[0][1], fake.messages
    fake.write_status("error_flag_vr = 77\n")


# --------------------------------------------------------------- on a real pythonfmu FMU
@pytest.fixture(scope="module")
def body_fmu(tmp_path_factory) -> Path:
    return build_python_fmu("flapcosim_mujoco_body", tmp_path_factory.mktemp("shim_fmu"))


def test_installed_layout(body_fmu):
    with zipfile.ZipFile(body_fmu) as zf:
        names = zf.namelist()
        assert zf.read(f"resources/{STATUS_FILE}").decode().splitlines()[-1] == f"error_flag_vr = {VR_ERROR_FLAG}"
    assert "binaries/linux64/flapcosim_mujoco_body.so" in names
    assert "binaries/linux64/flapcosim_mujoco_body_pythonfmu.so" in names
    assert "binaries/win64/flapcosim_mujoco_body.dll" in names  # left as pythonfmu built it
    assert validate_fmu(str(body_fmu)) == []


def test_install_refuses_a_second_shim_and_keeps_the_fmu(body_fmu, tmp_path):
    copy = tmp_path / body_fmu.name
    copy.write_bytes(body_fmu.read_bytes())
    with pytest.raises(ValueError, match="already has the status shim"):
        install_status_shim(copy, VR_ERROR_FLAG)
    assert copy.read_bytes() == body_fmu.read_bytes()
    assert [p.name for p in tmp_path.iterdir()] == [copy.name]  # no temporary file left


def test_install_needs_a_linux64_library(body_fmu, tmp_path):
    stripped = tmp_path / "stripped.fmu"
    with zipfile.ZipFile(body_fmu) as src, zipfile.ZipFile(stripped, "w") as dst:
        for info in src.infolist():
            if not info.filename.startswith("binaries/linux64/"):
                dst.writestr(info, src.read(info))
    with pytest.raises(ValueError, match="no binaries/linux64/flapcosim_mujoco_body.so"):
        install_status_shim(stripped, VR_ERROR_FLAG)


def test_real_fmu_in_a_folder_with_a_space(body_fmu, tmp_path):
    """fmpy passes the resources as a percent-encoded file:/// URI (' ' -> %20)."""
    unzip = extract(str(body_fmu), unzipdir=str(tmp_path / "with space"))
    slave = FMU2Slave(guid=_guid(body_fmu), unzipDirectory=unzip, modelIdentifier="flapcosim_mujoco_body",
                      instanceName="spaced")
    slave.instantiate()
    slave.setupExperiment(startTime=0.0)
    slave.enterInitializationMode()
    slave.setReal([20], [-1.0])  # mass <= 0
    with pytest.raises(FMICallException) as err:
        slave.exitInitializationMode()
    assert err.value.status == ERROR
    slave.freeInstance()


def _guid(fmu: Path) -> str:
    from fmpy import read_model_description

    return read_model_description(str(fmu)).guid
