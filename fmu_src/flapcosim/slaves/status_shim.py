"""Put flapcosim's FMI status shim in front of a pythonfmu FMU's linux64 library.

pythonfmu 0.7 reports a Python slave's errors as fmi2Discard (do_step -> False) or not
at all (exit_initialization_mode's result is ignored). The shim (fmi2_status_shim.c,
compiled here) becomes `binaries/linux64/<modelIdentifier>.so`, forwards every FMI 2.0
co-simulation call to pythonfmu's library, renamed `<modelIdentifier>_pythonfmu.so`,
and returns fmi2Error for a discarded doStep and for an exitInitializationMode after
which the slave's Integer error flag is set. The flag's value reference travels in
`resources/flapcosim_status.txt`.

Only linux64 is shimmed: on Windows (pythonfmu's win64 DLL, left as built) errors stay
fmi2Discard, and a failed initialization shows as NaN outputs plus the logged error.
"""
from __future__ import annotations

import os
import shutil
import subprocess
import tempfile
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

SHIM_SOURCE = Path(__file__).resolve().parent / "fmi2_status_shim.c"
STATUS_FILE = "flapcosim_status.txt"
INNER_SUFFIX = "_pythonfmu.so"  # must match INNER_SUFFIX in the C source


def compile_status_shim(dest: Path, cc: str | None = None) -> Path:
    """Compile the shim into the shared library `dest` (gcc, against fmpy's FMI 2.0 headers)."""
    from flapcosim.slaves.build_structure_fmus import fmi2_header_dir

    compiler = cc or os.environ.get("CC", "gcc")
    if shutil.which(compiler) is None:
        raise FileNotFoundError(f"C compiler {compiler!r} not found; the FMI status shim needs one (set CC)")
    cmd = [
        compiler,
        "-shared", "-fPIC", "-O2", "-std=c99", "-Wall", "-Wextra",
        f"-I{fmi2_header_dir()}", str(SHIM_SOURCE), "-o", str(dest), "-ldl", "-pthread",
    ]
    result = subprocess.run(cmd, capture_output=True, text=True)
    if result.returncode != 0:
        raise RuntimeError(f"compiling the FMI status shim failed:\n{' '.join(cmd)}\n{result.stderr}")
    return dest


def _model_identifier(fmu: zipfile.ZipFile) -> str:
    root = ET.fromstring(fmu.read("modelDescription.xml"))
    cs = root.find("CoSimulation")
    if cs is None:
        raise ValueError("the FMU has no CoSimulation interface")
    return cs.attrib["modelIdentifier"]


def install_status_shim(fmu_path: Path, error_flag_vr: int) -> None:
    """Rewrite the built pythonfmu FMU `fmu_path` in place so that its linux64 library is the shim.

    `error_flag_vr` is the value reference of the slave's Integer error flag (1 after a
    failed initialization or doStep). Raises ValueError for an FMU without a linux64
    library or one that already has the shim.
    """
    fmu_path = Path(fmu_path)
    if not (isinstance(error_flag_vr, int) and 0 <= error_flag_vr <= 0xFFFFFFFF):
        raise ValueError(f"error_flag_vr must be an unsigned 32-bit value reference, got {error_flag_vr!r}")
    with zipfile.ZipFile(fmu_path) as src:
        mid = _model_identifier(src)
        names = src.namelist()
        library = f"binaries/linux64/{mid}.so"
        renamed = f"binaries/linux64/{mid}{INNER_SUFFIX}"
        if library not in names:
            raise ValueError(f"{fmu_path}: no {library} to put the status shim in front of")
        if renamed in names:
            raise ValueError(f"{fmu_path}: already has the status shim ({renamed})")
        with tempfile.TemporaryDirectory(prefix="flapcosim_shim_") as tmp:
            shim = compile_status_shim(Path(tmp) / f"{mid}.so")
            # Write next to the FMU and replace it at the end: an error leaves the original intact.
            fd, tmp_fmu = tempfile.mkstemp(prefix=fmu_path.stem + ".", suffix=".tmp", dir=fmu_path.parent)
            os.close(fd)
            try:
                with zipfile.ZipFile(tmp_fmu, "w", zipfile.ZIP_DEFLATED) as dst:
                    for info in src.infolist():
                        data = src.read(info)
                        if info.filename == library:
                            info.filename = renamed
                        elif info.filename == f"resources/{STATUS_FILE}":
                            continue
                        dst.writestr(info, data)
                    dst.write(shim, library)
                    dst.writestr(f"resources/{STATUS_FILE}",
                                 "# flapcosim FMI status shim (binaries/linux64): value reference of the\n"
                                 "# slave's Integer error flag, read by fmi2ExitInitializationMode\n"
                                 f"error_flag_vr = {error_flag_vr}\n")
                os.replace(tmp_fmu, fmu_path)
            except BaseException:
                os.unlink(tmp_fmu)
                raise
