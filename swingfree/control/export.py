"""The generated controller without Python: C sources, a header, a loop program and recorded measurements.

``export_controller(problem, out)`` writes into ``out``:

- ``sf_controller.c``, ``sf_controller.h``: CasADi's C of ``sf_controller_update(k, measurement, memory) ->
  (command, memory_out, diagnostics)`` (``update.build_update``), the plan's table inside;
- ``sf_controller_data.h``: the sizes, the initial memory, the period, the named layouts (as comments);
- ``run_controller.c``: reads ``measurements.csv``, runs the loop (static work arrays, one call per row),
  writes the commands and prints its update times; ``build.sh`` builds ``run_controller`` with ``cc``;
- ``measurements.csv``: the measurements of a closed-loop run of the problem on its bench with this
  controller; ``commands_python.csv``: the same Function's commands for them, called in-process.

``./run_controller measurements.csv commands.csv`` writes the columns of ``commands_python.csv``.
"""

from __future__ import annotations

import csv
import os
import shutil
import tempfile
from pathlib import Path

import casadi as ca
import numpy as np

from ..errors import SwingfreeError
from .generated import CMD, DIAG, MEASUREMENT_NAMES, STATE_NAMES

#: the columns of measurements.csv
MEASUREMENT_COLUMNS = ("k", "t", *MEASUREMENT_NAMES)
#: the columns of commands.csv: the update, the command's period start, its task state, jerk and lead
COMMAND_COLUMNS = ("k", "t0", *STATE_NAMES[:9], "x_H_ddd", "y_H_ddd", "phi_ddd", "lead", "lead_rate")

_MAIN = r"""/* The generated controller's loop on recorded measurements (swingfree export-controller).
 * Usage: ./run_controller measurements.csv commands.csv
 * Static memory only; one call of sf_controller_update per measurement row. */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include "sf_controller.h"
#include "sf_controller_data.h"

static const casadi_real *arg[SF_SZ_ARG];
static casadi_real *res[SF_SZ_RES];
static casadi_int iw[SF_SZ_IW + 1];
static casadi_real w[SF_SZ_W + 1];
static casadi_real memory[SF_N_MEMORY], memory_out[SF_N_MEMORY];
static casadi_real command[SF_N_COMMAND], diagnostics[SF_N_DIAGNOSTICS];
static double times[SF_MAX_ROWS];

static int cmp(const void *a, const void *b) {
  double x = *(const double *)a, y = *(const double *)b;
  return (x > y) - (x < y);
}

int main(int argc, char **argv) {
  if (argc != 3) {
    fprintf(stderr, "usage: %s measurements.csv commands.csv\n", argv[0]);
    return 2;
  }
  FILE *in = fopen(argv[1], "r");
  if (!in) {
    fprintf(stderr, "run_controller: cannot read %s\n", argv[1]);
    return 2;
  }
  char line[4096];
  if (!fgets(line, sizeof line, in) || strncmp(line, SF_MEASUREMENT_HEADER, strlen(SF_MEASUREMENT_HEADER))) {
    fprintf(stderr, "run_controller: %s: expected the header %s\n", argv[1], SF_MEASUREMENT_HEADER);
    fclose(in);
    return 2;
  }
  FILE *out = fopen(argv[2], "w");
  if (!out) {
    fprintf(stderr, "run_controller: cannot write %s\n", argv[2]);
    fclose(in);
    return 2;
  }
  fprintf(out, "%s\n", SF_COMMAND_HEADER);
  memcpy(memory, SF_MEMORY0, sizeof memory);
  int n = 0;
  while (fgets(line, sizeof line, in)) {
    double k, t, m[SF_N_MEASUREMENT];
    if (sscanf(line, "%lf,%lf,%lf,%lf,%lf,%lf,%lf,%lf", &k, &t, m, m + 1, m + 2, m + 3, m + 4, m + 5) != 8) {
      fprintf(stderr, "run_controller: %s row %d: expected %d numbers\n", argv[1], n + 2, 2 + SF_N_MEASUREMENT);
      fclose(in);
      fclose(out);
      return 2;
    }
    if (n >= SF_MAX_ROWS || k != (double)n) {
      fprintf(stderr, "run_controller: %s row %d: expected k = %d (at most %d rows)\n", argv[1], n + 2, n,
              SF_MAX_ROWS);
      fclose(in);
      fclose(out);
      return 2;
    }
    arg[0] = &k;
    arg[1] = m;
    arg[2] = memory;
    res[0] = command;
    res[1] = memory_out;
    res[2] = diagnostics;
    struct timespec a, b;
    clock_gettime(CLOCK_MONOTONIC, &a);
    int flag = sf_controller_update(arg, res, iw, w, 0);
    clock_gettime(CLOCK_MONOTONIC, &b);
    if (flag) {
      fprintf(stderr, "run_controller: the update failed at k = %d\n", n);
      fclose(in);
      fclose(out);
      return 5;
    }
    times[n] = (b.tv_sec - a.tv_sec) * 1e3 + (b.tv_nsec - a.tv_nsec) * 1e-6;
    memcpy(memory, memory_out, sizeof memory);
    fprintf(out, "%d,%.17g", n, (n + 1) * SF_PERIOD);
    for (int i = 0; i < SF_N_COMMAND; ++i) fprintf(out, ",%.17g", command[i]);
    fprintf(out, "\n");
    ++n;
  }
  fclose(in);
  fclose(out);
  if (n > 0) {
    qsort(times, n, sizeof times[0], cmp);
    printf("run_controller: %d updates; update time median %.3f ms, p99 %.3f ms, max %.3f ms\n", n,
           times[n / 2], times[(int)(0.99 * (n - 1))], times[n - 1]);
  }
  return 0;
}
"""

_BUILD = """#!/bin/sh
# Builds run_controller from the generated controller with the system's C compiler.
set -e
cd "$(dirname "$0")"
${CC:-cc} ${CFLAGS:--O2} -o run_controller run_controller.c sf_controller.c -lm
"""


def _data_header(fn: ca.Function, memory0, period: float, rows: int, layout) -> str:
    fields = "\n".join(f" *   {name}: {off} .. {off + n - 1}" for name, (off, _, n) in layout.fields.items())
    diag = "\n".join(f" *   {name}: {off} .. {off + n - 1}" for name, (off, _, n) in DIAG.fields.items())
    values = ",\n  ".join(", ".join(f"{v:.17g}" for v in memory0[i:i + 4]) for i in range(0, memory0.size, 4))
    return f"""/* Sizes and the initial memory of sf_controller_update (swingfree export-controller).
 * memory (named slices):
{fields}
 * diagnostics:
{diag}
 */
#ifndef SF_CONTROLLER_DATA_H
#define SF_CONTROLLER_DATA_H
#define SF_SZ_ARG {fn.sz_arg()}
#define SF_SZ_RES {fn.sz_res()}
#define SF_SZ_IW {fn.sz_iw()}
#define SF_SZ_W {fn.sz_w()}
#define SF_N_MEASUREMENT {len(MEASUREMENT_NAMES)}
#define SF_N_MEMORY {memory0.size}
#define SF_N_COMMAND {CMD.size}
#define SF_N_DIAGNOSTICS {DIAG.size}
#define SF_MAX_ROWS {rows}
#define SF_PERIOD {period!r}
#define SF_MEASUREMENT_HEADER "{",".join(MEASUREMENT_COLUMNS)}"
#define SF_COMMAND_HEADER "{",".join(COMMAND_COLUMNS)}"
static const double SF_MEMORY0[SF_N_MEMORY] = {{
  {values}
}};
#endif
"""


class Recorder:
    """A controller that records every measurement it is given (the rest is the wrapped controller's)."""

    def __init__(self, controller):
        self.__dict__["_ctl"] = controller
        self.__dict__["measurements"] = []

    def update(self, measurement):
        self.measurements.append(measurement)
        return self._ctl.update(measurement)

    def __getattr__(self, name):
        return getattr(self._ctl, name)


def measurement_rows(measurements) -> np.ndarray:
    """(n, 8): k, t and the six values of each measurement."""
    return np.array([[k, m.t, *m.values, *np.asarray(m.joints, float).ravel()]
                     for k, m in enumerate(measurements)], dtype=float)


def replay(controller, rows) -> np.ndarray:
    """The generated Function's commands (n, len(COMMAND_COLUMNS)) for measurement rows (n, 8), called
    in-process from the initial memory (the controller's own state is not touched)."""
    memory = controller.memory0.copy()
    out = []
    for row in rows:
        cmd, memory, _ = (a.copy() for a in controller._update(float(row[0]), row[2:], memory))
        out.append(np.r_[row[0], (row[0] + 1) * controller.period, cmd])
    return np.array(out)


def write_csv(path: Path, columns, rows) -> None:
    """A CSV of full-precision numbers (17 significant digits)."""
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(columns)
        for r in rows:
            w.writerow([f"{v:.17g}" for v in r])


def read_csv(path) -> np.ndarray:
    """The numbers of a CSV written by ``write_csv`` or run_controller (n, columns)."""
    return np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)


def export_controller(problem, out, controller=None) -> dict:
    """Write the exported controller of ``problem`` into the folder ``out`` (see the module docstring).

    ``controller``: a ``GeneratedController`` of the problem (else made here). Everything is written to a
    temporary folder first and moved into place at the end (no partial export). Returns a summary dict.
    """
    from ..closedloop import make_controller, run_closed_loop, run_summary
    from .generated_controller import GeneratedController

    out = Path(out)
    if out.exists() and (not out.is_dir() or (any(out.iterdir()) and not (out / "build.sh").exists())):
        raise SwingfreeError(f"--out {out}: expected a new folder, an empty one or an earlier export (it holds "
                             "other files)")
    if controller is None:
        spec = problem.closed_loop
        delay, period = (spec.sensors.delay, spec.sensors.period) if spec is not None else (0.0, 0.05)
        if delay > period + 1e-12:
            raise SwingfreeError(f"[sensors] delay_s = {delay}: the generated controller expects a delay of at most "
                                 f"one control period ({period} s)")
        controller = GeneratedController(make_controller(problem), delay)
    recorder = Recorder(controller)
    run = run_closed_loop(problem, controller=recorder)
    rows = measurement_rows(recorder.measurements)
    commands = replay(controller, rows)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=".export-", dir=out.parent))
    os.chmod(tmp, 0o755)
    try:
        cg = ca.CodeGenerator("sf_controller.c", {"with_header": True})
        cg.add(controller.function)
        cg.generate(str(tmp) + os.sep)
        (tmp / "sf_controller_data.h").write_text(_data_header(controller.function, controller.memory0,
                                                               controller.period, max(len(rows), 1) + 16,
                                                               controller.layout))
        (tmp / "run_controller.c").write_text(_MAIN)
        (tmp / "build.sh").write_text(_BUILD)
        os.chmod(tmp / "build.sh", 0o755)
        write_csv(tmp / "measurements.csv", MEASUREMENT_COLUMNS, rows)
        write_csv(tmp / "commands_python.csv", COMMAND_COLUMNS, commands)
        if out.exists():
            shutil.rmtree(out)
        os.replace(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    summary = run_summary(run)
    return {"updates": len(rows), "status": summary["status"], "residual_swing_deg": summary["residual_swing_deg"],
            "min_us_dyn": summary["min_us_dyn"], "files": sorted(p.name for p in out.iterdir())}
