"""The aero FMU in a non-Python host: a small C master with the notes' environment recipe.

The C program dlopens the FMU's binary, runs 6 steps with a save / trial / restore
at every step and prints the loads with 17 digits; they must equal the in-process
core bit for bit. It also checks that a wrong step size returns fmi2Error (the
status shim in front of pythonfmu's library, which would say fmi2Discard).
"""
from __future__ import annotations

import os
import shutil
import subprocess
import sys
import sysconfig
import zipfile
from pathlib import Path

import fmpy
import numpy as np
import pytest

from test_aero_fmu_support import DT, build_fmu, in_process_run, prescribed_state

C_HOST = r"""
#include <dlfcn.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include "fmi2Functions.h"

static void logger(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status,
                   fmi2String category, fmi2String message, ...) {
    fprintf(stderr, "LOG %d %s\n", (int)status, message);
}

#define LOAD(f) f##TYPE *f = (f##TYPE *)dlsym(lib, #f); if (!f) { printf("missing %s\n", #f); return 2; }

int main(int argc, char **argv) {
    /* argv: library, resource URI, guid, then 12*(steps+1) state values */
    void *lib = dlopen(argv[1], RTLD_NOW | RTLD_LOCAL);
    if (!lib) { printf("dlopen failed: %s\n", dlerror()); return 2; }
    LOAD(fmi2Instantiate) LOAD(fmi2SetupExperiment) LOAD(fmi2EnterInitializationMode)
    LOAD(fmi2ExitInitializationMode) LOAD(fmi2SetReal) LOAD(fmi2GetReal) LOAD(fmi2DoStep)
    LOAD(fmi2GetFMUstate) LOAD(fmi2SetFMUstate) LOAD(fmi2FreeFMUstate) LOAD(fmi2Terminate)
    LOAD(fmi2FreeInstance)
    fmi2CallbackFunctions cb = {logger, calloc, free, NULL, NULL};
    fmi2Component c = fmi2Instantiate("aero", fmi2CoSimulation, argv[3], argv[2], &cb, fmi2False, fmi2True);
    if (!c) { printf("instantiate failed\n"); return 2; }
    int steps = (argc - 4) / 12 - 1;
    double dt = %DT%;
    fmi2ValueReference in_vr[12], out_vr[6];
    for (int i = 0; i < 12; i++) in_vr[i] = i;
    for (int i = 0; i < 6; i++) out_vr[i] = 12 + i;
    double x[12], trial[12], y[6];
    if (fmi2SetupExperiment(c, fmi2False, 0.0, 0.0, fmi2False, 0.0) != fmi2OK) return 3;
    if (fmi2EnterInitializationMode(c) != fmi2OK) return 3;
    for (int i = 0; i < 12; i++) x[i] = atof(argv[4 + i]);
    fmi2SetReal(c, in_vr, 12, x);
    if (fmi2ExitInitializationMode(c) != fmi2OK) return 3;
    fmi2GetReal(c, out_vr, 6, y);
    printf("L"); for (int i = 0; i < 6; i++) printf(" %.17g", y[i]); printf("\n");
    for (int n = 0; n < steps; n++) {
        for (int i = 0; i < 12; i++) x[i] = atof(argv[4 + 12 * (n + 1) + i]);
        fmi2FMUstate s = NULL;
        if (fmi2GetFMUstate(c, &s) != fmi2OK) return 4;
        for (int k = 0; k < 2; k++) {  /* two trials with a perturbed state, restored */
            for (int i = 0; i < 12; i++) trial[i] = x[i];
            trial[8] += 0.3 * (k + 1);
            fmi2SetReal(c, in_vr, 12, trial);
            if (fmi2DoStep(c, n * dt, dt, fmi2False) != fmi2OK) return 5;
            if (fmi2SetFMUstate(c, s) != fmi2OK) return 6;
        }
        fmi2SetReal(c, in_vr, 12, x);
        if (n == 0) printf("WRONG_DT_STATUS %d\n", (int)fmi2DoStep(c, 0.0, 2 * dt, fmi2False));
        if (fmi2DoStep(c, n * dt, dt, fmi2False) != fmi2OK) return 7;
        fmi2FreeFMUstate(c, &s);
        fmi2GetReal(c, out_vr, 6, y);
        printf("L"); for (int i = 0; i < 6; i++) printf(" %.17g", y[i]); printf("\n");
    }
    fmi2Terminate(c);
    fmi2FreeInstance(c);
    fflush(stdout);
    _exit(0);  /* skip pythonfmu's static teardown (exit-abort trap of the notes) */
}
"""


def _libpython() -> Path | None:
    name = sysconfig.get_config_var("LDLIBRARY")
    libdir = sysconfig.get_config_var("LIBDIR")
    if not name or not libdir or not name.endswith(".so") and ".so." not in name:
        return None
    path = Path(libdir) / name
    return path if path.is_file() else None


@pytest.mark.slow
@pytest.mark.skipif(shutil.which("gcc") is None or _libpython() is None, reason="needs gcc and a shared libpython")
def test_c_host_with_environment_recipe(tmp_path_factory, tmp_path):
    fmu, vehicle = build_fmu(tmp_path_factory, "a")
    steps = 6
    _, _, ref = in_process_run(vehicle, steps)
    unzipped = tmp_path / "fmu"
    with zipfile.ZipFile(fmu) as zf:
        zf.extractall(unzipped)
    md = fmpy.read_model_description(str(fmu))
    library = unzipped / "binaries" / "linux64" / f"{md.coSimulation.modelIdentifier}.so"
    headers = Path(fmpy.__file__).parent / "c-code"
    source = tmp_path / "host.c"
    source.write_text(C_HOST.replace("%DT%", repr(DT)))
    host = tmp_path / "host"
    subprocess.run(["gcc", "-O1", "-I", str(headers), str(source), "-o", str(host), "-ldl"], check=True,
                   capture_output=True, timeout=120)

    # The recipe: libpython preloaded, PYTHONHOME = the base installation, and the
    # site-packages holding flapcosim. An editable install hooks in through a .pth
    # file, which Python processes only for site directories, so a sitecustomize
    # adds the virtualenv's site-packages as one.
    site_packages = sysconfig.get_paths()["purelib"]
    custom = tmp_path / "site"
    custom.mkdir()
    (custom / "sitecustomize.py").write_text(f"import site\nsite.addsitedir({site_packages!r})\n")
    env = dict(os.environ)
    env.update(LD_PRELOAD=str(_libpython()), PYTHONHOME=sys.base_prefix,
               PYTHONPATH=os.pathsep.join([str(custom), site_packages]))
    states = [repr(float(v)) for n in range(steps + 1) for v in prescribed_state(n)]
    uri = unzipped.joinpath("resources").resolve().as_uri()  # file:///..., never file:/...
    assert uri.startswith("file:///")
    result = subprocess.run([str(host), str(library), uri, md.guid, *states], capture_output=True, text=True,
                            timeout=300, env=env, cwd=tmp_path)
    assert result.returncode == 0, result.stdout + result.stderr
    lines = result.stdout.splitlines()
    loads = np.array([[float(v) for v in line.split()[1:]] for line in lines if line.startswith("L ")])
    assert loads.shape == (steps + 1, 6)
    assert np.array_equal(loads, ref)
    assert "WRONG_DT_STATUS 3" in lines  # fmi2Error
    assert "communication step size" in result.stderr
