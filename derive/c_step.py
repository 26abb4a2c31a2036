"""The closed-loop step API of the C bundle: ``generated/c/slipwmr_step.{h,c}``.

For each loop in :data:`LOOPS` (plant, controller, controller dynamics, all emitted
functions) this writes C functions built on the CasADi-generated ones:

* ``slipwmr_<loop>_control(z, p, gains, u, work)``: the controller at a sample;
* ``slipwmr_<loop>_rhs(z, u, p, gains, zdot, work)``: ``[plant; controller dynamics]``;
* ``slipwmr_<loop>_step(x, xc, p, gains, dt, substeps, x_next, xc_next, u, work)``: one
  control period exactly as :func:`slipwmr.engine.simulate` runs it: the controller once at
  the sample, its output held over ``substeps`` classical RK4 steps of ``h = dt/substeps``
  of ``z = [x; xc]``, with the engine's arithmetic order
  (``z + h/2 k1``, ``z + h/6 (k1 + 2 k2 + 2 k3 + k4)``);
* ``slipwmr_<loop>_work_check()``: 0 when the static work arrays cover every function's
  ``*_work()`` sizes.

Memory is fixed: the caller owns one ``slipwmr_<loop>_work`` (a struct of static arrays
sized from CasADi's ``*_SZ_ARG/RES/IW/W`` constants, the numbers its ``*_work`` functions
report); nothing is allocated in a step. ``x_next`` may alias ``x`` (and ``xc_next``
``xc``). Written by ``make derive``; never edited by hand.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

#: loop name -> (plant, controller, controller dynamics): the Sec. 4.2 turning loop
LOOPS: dict[str, tuple[str, str, str]] = {
    "turning": ("model_full_rhs", "turning_controller", "turning_controller_dynamics"),
}
BASENAME = "slipwmr_step"


class CStepError(ValueError):
    """A loop's functions do not have the ports the step API needs."""


def _ports(entry: dict[str, Any], kind: str) -> list[dict[str, Any]]:
    return list(entry[kind])


def _size(entry: dict[str, Any], name: str) -> int:
    for p in entry["inputs"]:
        if p["name"] == name:
            return int(p["shape"][0])
    raise CStepError(f"{entry.get('file')}: no input {name!r}")


def _call(fn: str, entry: dict[str, Any], loop: str, out_ptr: str) -> list[str]:
    """C statements evaluating ``fn`` into ``out_ptr`` with args taken by port name."""
    up = loop.upper()
    where = {"x": "z", "xc": f"z + SLIPWMR_{up}_NX", "u": "u", "p": "p", "gains": "gains"}
    lines = []
    for i, p in enumerate(entry["inputs"]):
        if p["name"] not in where:
            raise CStepError(f"{fn}: input {p['name']!r} is not one of {sorted(where)}")
        lines.append(f"  wk->arg[{i}] = {where[p['name']]};")
    if len(entry["outputs"]) != 1:
        raise CStepError(f"{fn}: the step API needs exactly one output")
    lines.append(f"  wk->res[0] = {out_ptr};")
    lines.append(f"  return {fn}(wk->arg, wk->res, wk->iw, wk->w, 0);")
    return lines


def _doc_ports(entry: dict[str, Any], name: str) -> list[str]:
    for p in entry["inputs"] + entry["outputs"]:
        if p["name"] == name:
            docs = p.get("docs") or [""] * len(p["labels"])
            return [f" *     [{i}] {lab} [{u}]: {d}" for i, (lab, u, d)
                    in enumerate(zip(p["labels"], p["units"], docs, strict=True))]
    raise CStepError(f"no port {name!r}")


def render(loop: str, functions: dict[str, dict[str, Any]]) -> tuple[str, str]:
    """Return the header and source text of ``loop``'s step API."""
    plant, ctrl, dyn = LOOPS[loop]
    for fn in (plant, ctrl, dyn):
        if fn not in functions:
            raise CStepError(f"loop {loop}: {fn} is not emitted")
    ep, ec, ed = functions[plant], functions[ctrl], functions[dyn]
    nx, nxc = _size(ep, "x"), _size(ed, "xc")
    nu, npar, ng = _size(ep, "u"), _size(ep, "p"), _size(ec, "gains")
    if ec["outputs"][0]["shape"][0] != nu or ed["outputs"][0]["shape"][0] != nxc:
        raise CStepError(f"loop {loop}: controller/dynamics output sizes do not match")
    up = loop.upper()
    fns = (plant, ctrl, dyn)

    def mx(suffix: str) -> str:
        a, b, c = (f"{f}_SZ_{suffix}" for f in fns)
        return f"SLIPWMR_MAX(SLIPWMR_MAX({a}, {b}), {c})"

    h = [f"/* {BASENAME}.h: the closed-loop step API of the {loop} loop, on the CasADi functions",
         " * of slipwmr_generated.h. Written by `make derive` (derive/c_step.py).",
         " * Do NOT modify by hand.",
         " *",
         f" * z = [x; xc]: plant state x ({nx}, {plant}) and controller state xc ({nxc}).",
         f" * One control period (slipwmr_{loop}_step) is what slipwmr.engine.simulate runs:",
         f" *   u = {ctrl}(x, xc, p, gains) at the sample, held;",
         " *   substeps classical RK4 steps of h = dt/substeps of",
         f" *   dz/dt = [{plant}(x, u, p); {dyn}(x, xc, u, p, gains)].",
         " * Fixed memory: one slipwmr_" + loop + "_work per caller (static arrays sized from",
         " * CasADi's *_SZ_* constants); no allocation in a step; x_next may alias x.",
         " * Every function returns 0 on success, nonzero if a CasADi call failed or an",
         " * argument is invalid (dt <= 0, substeps < 1).",
         " *",
         " * x (plant state):", *_doc_ports(ep, "x"),
         " * xc (controller state):", *_doc_ports(ed, "xc"),
         " * u (held input):", *_doc_ports(ep, "u"),
         " * p (plant parameters):", *_doc_ports(ep, "p"),
         " * gains (controller gains):", *_doc_ports(ec, "gains"),
         " */",
         f"#ifndef SLIPWMR_STEP_{up}_H", f"#define SLIPWMR_STEP_{up}_H", "",
         '#include "slipwmr_generated.h"', "",
         "#ifdef __cplusplus", 'extern "C" {', "#endif", "",
         "#ifndef SLIPWMR_MAX", "#define SLIPWMR_MAX(a, b) ((a) > (b) ? (a) : (b))", "#endif",
         f"#define SLIPWMR_{up}_NX {nx}", f"#define SLIPWMR_{up}_NXC {nxc}",
         f"#define SLIPWMR_{up}_NZ {nx + nxc}", f"#define SLIPWMR_{up}_NU {nu}",
         f"#define SLIPWMR_{up}_NP {npar}", f"#define SLIPWMR_{up}_NGAINS {ng}",
         f"#define SLIPWMR_{up}_SZ_ARG {mx('ARG')}", f"#define SLIPWMR_{up}_SZ_RES {mx('RES')}",
         f"#define SLIPWMR_{up}_SZ_IW SLIPWMR_MAX({mx('IW')}, 1)",
         f"#define SLIPWMR_{up}_SZ_W SLIPWMR_MAX({mx('W')}, 1)", "",
         f"/* Work memory of the {loop} loop: owned by the caller, reused by every step. */",
         "typedef struct {",
         f"  const casadi_real *arg[SLIPWMR_{up}_SZ_ARG];",
         f"  casadi_real *res[SLIPWMR_{up}_SZ_RES];",
         f"  casadi_int iw[SLIPWMR_{up}_SZ_IW];",
         f"  casadi_real w[SLIPWMR_{up}_SZ_W];",
         f"  casadi_real z[SLIPWMR_{up}_NZ], zt[SLIPWMR_{up}_NZ];",
         f"  casadi_real k1[SLIPWMR_{up}_NZ], k2[SLIPWMR_{up}_NZ], k3[SLIPWMR_{up}_NZ],"
         f" k4[SLIPWMR_{up}_NZ];",
         f"}} slipwmr_{loop}_work;", "",
         "/* 0 if the static work arrays cover the sizes CasADi's *_work functions report. */",
         f"int slipwmr_{loop}_work_check(void);", "",
         f"/* u = {ctrl}(z[0:NX], z[NX:NZ], p, gains): the controller at a sample. */",
         f"int slipwmr_{loop}_control(const casadi_real *z, const casadi_real *p,",
         f"    const casadi_real *gains, casadi_real *u, slipwmr_{loop}_work *wk);", "",
         f"/* zdot = [{plant}; {dyn}] at (z, u): the integrated right-hand side. */",
         f"int slipwmr_{loop}_rhs(const casadi_real *z, const casadi_real *u,",
         "    const casadi_real *p, const casadi_real *gains, casadi_real *zdot,",
         f"    slipwmr_{loop}_work *wk);", "",
         "/* One control period of length dt: the controller at (x, xc), its output u held",
         " * over substeps RK4 steps; writes x_next, xc_next and u (the input applied). */",
         f"int slipwmr_{loop}_step(const casadi_real *x, const casadi_real *xc,",
         "    const casadi_real *p, const casadi_real *gains, casadi_real dt, int substeps,",
         "    casadi_real *x_next, casadi_real *xc_next, casadi_real *u,",
         f"    slipwmr_{loop}_work *wk);", "",
         "#ifdef __cplusplus", "}", "#endif", "", f"#endif /* SLIPWMR_STEP_{up}_H */", ""]
    nz = f"SLIPWMR_{up}_NZ"
    c = [f"/* {BASENAME}.c: the {loop} loop's step API (see {BASENAME}.h). Written by",
         " * `make derive` (derive/c_step.py). Do NOT modify by hand. */",
         f'#include "{BASENAME}.h"', "",
         "static int call_plant(const casadi_real *z, const casadi_real *u, const casadi_real *p,",
         f"    const casadi_real *gains, casadi_real *out, slipwmr_{loop}_work *wk) {{",
         "  (void)gains;", *_call(plant, ep, loop, "out"), "}", "",
         "static int call_dynamics(const casadi_real *z, const casadi_real *u,",
         "    const casadi_real *p, const casadi_real *gains, casadi_real *out,",
         f"    slipwmr_{loop}_work *wk) {{", *_call(dyn, ed, loop, "out"), "}", "",
         f"int slipwmr_{loop}_work_check(void) {{",
         "  casadi_int a, r, i, w;",
         *[f"  if ({f}_work(&a, &r, &i, &w) || a > SLIPWMR_{up}_SZ_ARG || "
           f"r > SLIPWMR_{up}_SZ_RES\n      || i > SLIPWMR_{up}_SZ_IW || w > SLIPWMR_{up}_SZ_W)"
           f" return 1;" for f in fns],
         "  return 0;", "}", "",
         f"int slipwmr_{loop}_control(const casadi_real *z, const casadi_real *p,",
         f"    const casadi_real *gains, casadi_real *u, slipwmr_{loop}_work *wk) {{",
         *_call(ctrl, ec, loop, "u"), "}", "",
         f"int slipwmr_{loop}_rhs(const casadi_real *z, const casadi_real *u,",
         "    const casadi_real *p, const casadi_real *gains, casadi_real *zdot,",
         f"    slipwmr_{loop}_work *wk) {{",
         "  if (call_plant(z, u, p, gains, zdot, wk)) return 1;",
         f"  return call_dynamics(z, u, p, gains, zdot + SLIPWMR_{up}_NX, wk);", "}", "",
         f"int slipwmr_{loop}_step(const casadi_real *x, const casadi_real *xc,",
         "    const casadi_real *p, const casadi_real *gains, casadi_real dt, int substeps,",
         "    casadi_real *x_next, casadi_real *xc_next, casadi_real *u,",
         f"    slipwmr_{loop}_work *wk) {{",
         "  casadi_real *z = wk->z, *zt = wk->zt;",
         "  casadi_real *k1 = wk->k1, *k2 = wk->k2, *k3 = wk->k3, *k4 = wk->k4;",
         "  casadi_real h, h2, h6;",
         "  int s, i;",
         "  if (!(dt > 0) || substeps < 1) return 2;",
         f"  for (i = 0; i < SLIPWMR_{up}_NX; ++i) z[i] = x[i];",
         f"  for (i = 0; i < SLIPWMR_{up}_NXC; ++i) z[SLIPWMR_{up}_NX + i] = xc[i];",
         f"  if (slipwmr_{loop}_control(z, p, gains, u, wk)) return 1;",
         "  /* the engine's order of operations (slipwmr.engine.ClosedLoop.kernels) */",
         "  h = dt / substeps;",
         "  h2 = h / 2;",
         "  h6 = h / 6;",
         "  for (s = 0; s < substeps; ++s) {",
         f"    if (slipwmr_{loop}_rhs(z, u, p, gains, k1, wk)) return 1;",
         f"    for (i = 0; i < {nz}; ++i) zt[i] = z[i] + h2 * k1[i];",
         f"    if (slipwmr_{loop}_rhs(zt, u, p, gains, k2, wk)) return 1;",
         f"    for (i = 0; i < {nz}; ++i) zt[i] = z[i] + h2 * k2[i];",
         f"    if (slipwmr_{loop}_rhs(zt, u, p, gains, k3, wk)) return 1;",
         f"    for (i = 0; i < {nz}; ++i) zt[i] = z[i] + h * k3[i];",
         f"    if (slipwmr_{loop}_rhs(zt, u, p, gains, k4, wk)) return 1;",
         f"    for (i = 0; i < {nz}; ++i)",
         "      z[i] = z[i] + h6 * (k1[i] + 2 * k2[i] + 2 * k3[i] + k4[i]);",
         "  }",
         f"  for (i = 0; i < SLIPWMR_{up}_NX; ++i) x_next[i] = z[i];",
         f"  for (i = 0; i < SLIPWMR_{up}_NXC; ++i) xc_next[i] = z[SLIPWMR_{up}_NX + i];",
         "  return 0;", "}", ""]
    return "\n".join(h), "\n".join(c)


def write(out_dir: Path, functions: dict[str, dict[str, Any]]) -> list[str]:
    """Write ``c/slipwmr_step.{h,c}`` for every loop; return the relative paths written."""
    cdir = out_dir / "c"
    cdir.mkdir(parents=True, exist_ok=True)
    if not all(f in functions for loop in LOOPS.values() for f in loop):
        return []  # a partial registry (tests' toy specs): no loop to step
    hdr, src = [], [f'#include "{BASENAME}.h"']
    for loop in LOOPS:
        h, c = render(loop, functions)
        hdr.append(h)
        src.append(c.replace(f'#include "{BASENAME}.h"\n', ""))
    (cdir / f"{BASENAME}.h").write_text("\n".join(hdr))
    (cdir / f"{BASENAME}.c").write_text("\n".join(src))
    return [f"c/{BASENAME}.h", f"c/{BASENAME}.c"]
