"""The MAVLink-free reference harness written beside an export: main.c, Makefile, README.md.

``main.c`` reads ``ref_um pos_um`` lines on stdin (one per 1 ms tick) and
prints the valve command ``u_uV`` per line; ``make check`` runs it on the
export's check vectors and compares with the engine's commands
(:mod:`ground_station.export.vectors`).
"""

from __future__ import annotations

__all__ = ["MAIN_C", "MAKEFILE", "CC_COMMAND", "render_readme"]

#: the one-line build without make
CC_COMMAND = "cc -std=c99 -O2 -Wall -Wextra -Werror -pedantic -o ctl_fx_main main.c ctl_fx.c"

MAIN_C = r"""/* main.c: reference harness of the ctl_fx export (no MAVLink, no hardware).
 * Reads "ref_um pos_um" per line on stdin, one line per 1 ms tick, and prints the
 * valve command u_uV per line: ./ctl_fx_main < check_in.txt. Exit 2 on a bad line. */
#include <errno.h>
#include <stdio.h>
#include <stdlib.h>

#include "ctl_fx.h"

static int parse_int32(const char **p, int32_t *out)
{
    char *end;
    long long v;
    errno = 0;
    v = strtoll(*p, &end, 10);
    if (end == *p || errno == ERANGE || v < INT32_MIN || v > INT32_MAX)
        return 0;
    *out = (int32_t)v;
    *p = end;
    return 1;
}

int main(void)
{
    ctl_fx_t c;
    char line[256];
    long n = 0;
    ctl_fx_init(&c);
    while (fgets(line, sizeof line, stdin)) {
        const char *p = line;
        int32_t ref_um, pos_um;
        ++n;
        if (!parse_int32(&p, &ref_um) || !parse_int32(&p, &pos_um)) {
            fprintf(stderr, "ctl_fx_main: line %ld: expected two integers 'ref_um pos_um' "
                    "(int32), got: %s", n, line);
            return 2;
        }
        printf("%ld\n", (long)ctl_fx_step(&c, ref_um, pos_um));
    }
    return 0;
}
"""

MAKEFILE = """# Build and check the ctl_fx export (README.md). Needs a C99 compiler and make.
CC ?= cc
CFLAGS ?= -std=c99 -O2 -Wall -Wextra -Werror -pedantic

ctl_fx_main: main.c ctl_fx.c ctl_fx.h
\t$(CC) $(CFLAGS) -o $@ main.c ctl_fx.c

# the compiled C against the engine's own commands for the same inputs, bit for bit
check: ctl_fx_main
\t./ctl_fx_main < check_in.txt > check_got.txt
\tcmp check_got.txt check_out.txt
\t@echo "ctl_fx: $$(wc -l < check_out.txt) valve commands equal the engine's, bit for bit"

clean:
\trm -f ctl_fx_main check_got.txt

.PHONY: check clean
"""


def render_readme(title: str, origin: str, n_vectors: int, n_limit: int,
                  in_max_um: int) -> str:
    """``README.md`` of the export folder."""
    return f"""# ctl_fx: {title}

Exported by `gcs export c` from {origin}.

- `ctl_fx.h`, `ctl_fx.c`: the controller. C99, integer only (no `float`/`double`),
  no dynamic memory, needs only `<stdint.h>`.
- `main.c`, `Makefile`: a reference harness, `ref_um pos_um` lines on stdin,
  `u_uV` lines out.
- `check_in.txt`, `check_out.txt`: {n_vectors} ticks of the firmware engine's
  closed-loop run of this controller on the default simulated plant (5 mm step,
  then +-150 mm swings; {n_limit} commands on the +-10 V limit) and its valve
  commands.

## Build and check

    make check

builds `ctl_fx_main` and compares its output on `check_in.txt` with the engine's
commands, bit for bit (`cmp`); it ends with
`ctl_fx: {n_vectors} valve commands equal the engine's, bit for bit`. Without make:

    {CC_COMMAND}
    ./ctl_fx_main < check_in.txt | cmp - check_out.txt

## Use on a microcontroller

Add `ctl_fx.c` and `ctl_fx.h` to the firmware, then

    ctl_fx_t ctl;
    ctl_fx_init(&ctl);
    /* every 1 ms (CTL_FX_TICK_US): */
    int32_t u_uV = ctl_fx_step(&ctl, ref_um, pos_um);   /* |u_uV| <= 10 000 000 */

`ctl_fx_reset(&ctl)` zeroes the filter states (the firmware does this at each
experiment start). `ctl_fx_step_q` is the same tick in the engine's internal
formats (um Q32 in, V Q40 out). The comment block at the top of `ctl_fx.c` states
the continuous controller, the discretisation, every section's Q format and the
worst-case range of every node for |ref_um|, |pos_um| <= {in_max_um}; any int32
input is defined behaviour (clamped, saturating). On a 32-bit core the compiler
supplies the 64-bit multiply and shift helpers (e.g. `__aeabi_lmul` on a Cortex-M0).
"""
