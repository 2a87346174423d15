"""Helpers for running the FMUs in hosts that have nothing of ours (not a test module).

- `c_host(...)`: a plain C FMI host, compiled here, run under an empty environment
  and, where the kernel lets us (root, mount namespaces), with the Python installation
  the FMU was built from and the project's virtualenv hidden under empty tmpfs mounts.
- `fmpy_only_venv(...)`: a fresh virtualenv holding fmpy and the packages fmpy itself
  needs, copied from this environment (no network): no flapcosim, numba or MuJoCo.
"""
from __future__ import annotations

import functools
import importlib.metadata
import os
import re
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import fmpy

FMI_HEADERS = Path(fmpy.__file__).parent / "c-code"
WEIRD_FOLDER = "Jürgen #1 a b"  # a non-ASCII letter, a '#', spaces: all percent-encoded in a file URI


def unpack(fmu: Path, parent: Path) -> Path:
    target = parent / WEIRD_FOLDER / fmu.stem
    target.mkdir(parents=True)
    with zipfile.ZipFile(fmu) as zf:
        zf.extractall(target)  # like fmpy: no file modes restored
    return target


def compile_c(source_text: str, folder: Path, name: str) -> Path:
    source = folder / f"{name}.c"
    source.write_text(source_text)
    exe = folder / name
    subprocess.run(["gcc", "-O1", "-std=c11", "-Wall", "-I", str(FMI_HEADERS), str(source), "-o", str(exe), "-ldl"],
                   check=True, capture_output=True, timeout=120)
    return exe


@functools.lru_cache(maxsize=None)
def _can_hide() -> bool:
    if shutil.which("unshare") is None or os.geteuid() != 0:
        return False
    probe = subprocess.run(["unshare", "-m", "sh", "-c", "mount -t tmpfs none /mnt"],
                           capture_output=True, timeout=30)
    return probe.returncode == 0


def hidden_paths() -> list[str]:
    """The build interpreter's installation and the virtualenv: what a foreign machine lacks."""
    paths = {os.path.realpath(sys.base_prefix), os.path.realpath(sys.prefix)}
    return sorted(p for p in paths if os.path.isdir(p))


def empty_env_command(argv: list[str], home: Path) -> tuple[list[str], bool]:
    """argv wrapped to run with `env -i PATH=/usr/bin:/bin HOME=…`, and with our Python hidden if possible."""
    inner = ["env", "-i", "PATH=/usr/bin:/bin", f"HOME={home}", *argv]
    if not _can_hide():
        return inner, False
    mounts = " && ".join(f"mount -t tmpfs none '{p}'" for p in hidden_paths())
    quoted = " ".join("'" + a.replace("'", "'\\''") + "'" for a in inner)
    return ["unshare", "-m", "sh", "-c", f"{mounts} && exec {quoted}"], True


def _requirements(name: str) -> list[str]:
    names = []
    for req in importlib.metadata.requires(name) or []:
        if "extra ==" in req:
            continue
        names.append(re.split(r"[ ;<>=!~\[(]", req, maxsplit=1)[0])
    return names


def fmpy_only_venv(folder: Path) -> Path:
    """A virtualenv with fmpy and its own requirements (copied), and nothing else; returns its python."""
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(folder)], check=True, timeout=120)
    python = folder / "bin" / "python"
    site = Path(subprocess.run([str(python), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                               check=True, capture_output=True, text=True).stdout.strip())
    todo, done = ["fmpy"], set()
    while todo:
        name = todo.pop()
        key = name.lower().replace("_", "-")
        if key in done or key == "cmake":  # cmake: fmpy's build helper for C sources, never imported
            continue
        done.add(key)
        dist = importlib.metadata.distribution(name)
        for file in dist.files or ():
            if str(file).startswith(".."):
                continue
            source = Path(dist.locate_file(file))
            if source.is_file() and "__pycache__" not in source.parts:
                target = site / str(file)
                target.parent.mkdir(parents=True, exist_ok=True)
                shutil.copy2(source, target)
        todo += _requirements(name)
    return python
