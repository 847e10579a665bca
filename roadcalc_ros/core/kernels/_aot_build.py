"""Build the AOT extensions of the kernel modules with ``numba.pycc`` (``_aot.py``; setup.sh
step 3b runs ``python -m roadcalc_ros.core.kernels --aot``).

``numba.pycc`` is deprecated upstream (numba's docs point to a successor not released yet);
it is kept here on evidence: it is present in the pinned numba 0.68.1, it generates the code
with numba's own pipeline (the results are the JIT's bit for bit, ``test/test_kernels.py``
and the other kernel tests check both), and the extension needs no numba at run time.  It
needs a C compiler at build time (numba's C helpers are compiled into each extension); where
there is none the build fails with a message and the kernels run through numba's JIT.

Each module's ``AOT`` table lists the variants (``_aot.parse`` codes); the build checks that
every specialisation ``warm()`` compiles for the JIT (the argument types of real calls) is
declared, then exports variant k of kernel f as ``f__k`` with the return type numba infers,
the kernel's own numba options (error model, ``nogil`` as release of the GIL), for the host
CPU.
"""
from __future__ import annotations

import os
import shutil
import sys
import tempfile
import time

from . import _aot


def _numba_type(spec):
    from numba import types
    code, nd, lay = spec
    if code == "tuple":
        return types.Tuple([_numba_type(x) for x in nd])
    t = {"f8": types.float64, "i8": types.int64, "b1": types.boolean,
         "c16": types.complex128}[code]
    return t if nd is None else types.Array(t, nd, lay)


def _code(t) -> str:
    """The signature code of a numba type (readonly dropped; 'F' arrays as 'A')."""
    from numba import types
    if isinstance(t, types.BaseTuple):
        return "(" + ",".join(_code(x) for x in t) + ")"
    if isinstance(t, types.Array):
        return f"{_code(t.dtype)}[{t.ndim}{'C' if t.layout == 'C' else ''}]"
    names = {types.float64: "f8", types.int64: "i8", types.boolean: "b1",
             types.complex128: "c16"}
    if t in names:
        return names[t]
    raise TypeError(f"no AOT code for numba type {t}")


def _accepts(decl, codes):
    """True if a declared variant takes arguments of the JIT's types ``codes``."""
    return len(decl) == len(codes) and all(
        (d[0] == c[0] == "tuple" and _accepts(d[1], c[1])) or
        (d[0] == c[0] != "tuple" and d[1] == c[1] and (d[2] == "A" or c[2] == "C"))
        for d, c in zip(decl, codes))


def missing_variants(mod):
    """{kernel: [signature codes]} of the JIT specialisations (after ``warm()``) that no
    declared variant of ``mod.AOT`` accepts."""
    table = getattr(mod, "AOT", {})
    out = {}
    for f in mod.ENTRIES:
        name = f.__name__
        decl = [_aot.parse(s) for s in table.get(name, ())]
        for sig in f.signatures:
            codes = [_aot.parse(_code(t))[0] for t in sig]
            if not any(_accepts(d, codes) for d in decl):
                out.setdefault(name, []).append(",".join(_code(t) for t in sig))
    return out


def _flags_patch(options_of):
    """numba.pycc compiles every export with default flags: give each its kernel's options
    (error model; nogil -> release the GIL in the wrapper)."""
    from numba.pycc import compiler as pc
    orig = pc.compile_extra

    def compile_extra(typingctx, targetctx, func, args, return_type, flags, *a, **k):
        opts = options_of.get(func)
        if opts:
            flags = flags.copy()
            flags.error_model = opts.get("error_model", "python")
            flags.release_gil = bool(opts.get("nogil", False))
            if opts.get("fastmath"):
                raise ValueError("AOT: fastmath kernels are not built (bit-identity)")
        return orig(typingctx, targetctx, func, args, return_type, flags, *a, **k)
    return pc, orig, compile_extra


def build(short: str, out_dir: str | None = None, verbose=False) -> str:
    """Compile module ``short``'s extension into ``out_dir`` (default: the first writable of
    ``_aot.search_dirs()``); returns its path."""
    from . import _jit
    _jit._import_numba()
    from numba.pycc import CC
    mod = _aot.jit_twin(short)
    mod.warm()
    miss = missing_variants(mod)
    if miss:
        lines = "\n".join(f"    {k!r}: {v!r}," for k, v in miss.items())
        raise RuntimeError(f"{short}.AOT does not declare the specialisations warm() compiles "
                           f"(add them):\n{lines}")
    h = _aot.source_hash(short)
    name = _aot.ext_name(short, h)
    cc = CC(name, source_module=mod)
    cc.target_cpu = "host"
    cc.verbose = verbose
    options_of = {}
    n = 0
    for fname, sigs in mod.AOT.items():
        disp = getattr(mod, fname)
        options_of[disp.py_func] = disp.targetoptions
        for k, s in enumerate(sigs):
            argtys = tuple(_numba_type(x) for x in _aot.parse(s))
            disp.compile(argtys)
            ret = disp.overloads[argtys].signature.return_type
            cc.export(f"{fname}__{k}", ret(*argtys))(disp.py_func)
            n += 1
    dirs = [out_dir] if out_dir else _aot.search_dirs()
    err = None
    for d in dirs:
        try:
            os.makedirs(d, exist_ok=True)
            probe = tempfile.mkdtemp(prefix=".rcaot-", dir=d)
        except OSError as e:
            err = e
            continue
        try:
            cc.output_dir = probe
            pc, orig, patched = _flags_patch(options_of)
            pc.compile_extra = patched
            try:
                cc.compile()
            finally:
                pc.compile_extra = orig
            fn = _aot.ext_filename(short, h)
            os.replace(os.path.join(probe, cc.output_file), os.path.join(d, fn))
            for old in os.listdir(d):          # earlier builds of this module
                if old.startswith(f"_rcaot_{short}_") and old != fn:
                    os.remove(os.path.join(d, old))
            return os.path.join(d, fn)
        finally:
            shutil.rmtree(probe, ignore_errors=True)
    raise OSError(f"no writable directory for the AOT kernels among {dirs} "
                  f"(set ROADCALC_AOT_DIR or NUMBA_CACHE_DIR): {err}")


def main(names=_aot.AOT_MODULES, out_dir=None) -> int:
    """Build the extensions of modules ``names`` that are missing or stale; 1 if one fails."""
    status = 0
    for short in names:
        if out_dir is None and _aot.find(short) is not None:
            continue
        t0 = time.perf_counter()
        try:
            p = build(short, out_dir)
        except Exception as e:          # a machine without a C compiler: the JIT runs
            print(f"roadcalc kernels: the AOT build of {short} failed ({type(e).__name__}: "
                  f"{e}); numba's JIT runs it", file=sys.stderr)
            status = 1
            continue
        print(f"roadcalc kernels: {short} built ahead of time in "
              f"{time.perf_counter() - t0:.1f} s ({os.path.getsize(p) / 1e6:.1f} MB, {p})")
    return status
