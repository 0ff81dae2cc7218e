"""A compiled composition's machine code, kept beside numba's cache and loaded without it.

numba's own cache loader spends ~0.3-0.6 s per process before it hands back a cached
callback (it sets up its whole typing and target machinery, which imports scipy.linalg),
more than a short ``twin simulate`` spends stepping. The callback needs none of that at
run time: it is one object file that calls a few C helpers of numba's runtime (error
paths) and the C library. So when numba compiles a composition, ``save`` keeps the
callback's object code with its symbol, the external symbols it uses and the CPU it was
compiled for; ``load`` links it with llvmlite's MCJIT in a later process and returns the
callback's address, or None (no file, another CPU or llvmlite, a symbol it cannot
resolve): the caller then takes numba's path, which gives the same code.
"""
from __future__ import annotations

import builtins
import ctypes
import pickle
import re
from pathlib import Path

_FORMAT = 1
_ENGINES = []   # the MCJIT engines of the loaded callbacks: their code lives as long as the process


def _host() -> tuple[str, str, str]:
    import llvmlite
    import llvmlite.binding as ll

    return ll.get_host_cpu_name(), ll.get_host_cpu_features().flatten(), llvmlite.__version__


def save(path: Path, cfunc) -> bool:
    """Keep a numba cfunc's object code at ``path`` (atomically); False if numba did not keep it."""
    from twin.core.files import atomic_write_bytes

    lib = cfunc._library
    try:
        obj = lib._get_compiled_object()
    except RuntimeError:   # numba compiled it without object caching
        return False
    undefined = sorted(set(re.findall(r'^declare [^@]*@"?([\w.$]+)', str(lib._final_module), re.M)))
    atomic_write_bytes(path, pickle.dumps({"format": _FORMAT, "host": _host(), "symbol": cfunc.native_name,
                                           "undefined": undefined, "object": obj}))
    return True


def load(path: Path):
    """The address of the callback kept at ``path``, linked in this process, or None."""
    try:
        kept = pickle.loads(path.read_bytes())
    except (OSError, pickle.UnpicklingError, EOFError, AttributeError, ValueError):
        return None
    if not isinstance(kept, dict) or kept.get("format") != _FORMAT or kept.get("host") != _host():
        return None
    import llvmlite.binding as ll

    _register_runtime_symbols(ll)
    for name in kept["undefined"]:
        if name.startswith("llvm.") or ll.address_of_symbol(name):
            continue
        address = _process_symbol(name)   # the Python C API, the C library
        if not address:
            return None   # LLVM would abort the process on an unresolved symbol
        ll.add_symbol(name, address)
    ll.initialize_native_target()
    ll.initialize_native_asmprinter()
    machine = ll.Target.from_default_triple().create_target_machine(opt=0, reloc="default", codemodel="jitdefault")
    engine = ll.create_mcjit_compiler(ll.parse_assembly(""), machine)
    engine.add_object_file(ll.ObjectFileRef.from_data(kept["object"]))
    engine.finalize_object()
    address = engine.get_function_address(kept["symbol"])
    if not address:
        return None
    _ENGINES.append(engine)
    return address


_REGISTERED = False


def _register_runtime_symbols(ll):
    """What numba adds to LLVM's symbol table before it links compiled code: its C helpers
    (numba_*), its runtime's (NRT_*), None and the built-in exceptions, and the Python C API."""
    global _REGISTERED
    if _REGISTERED:
        return
    _helperlib, _dynfunc, _nrt_python = _runtime_modules()
    symbols = {"_Py_NoneStruct": id(None)}
    for helpers in (_helperlib.c_helpers, _dynfunc.c_helpers):
        symbols.update({f"numba_{name}": address for name, address in helpers.items()})
    symbols.update({(name if name.startswith("_") else f"NRT_{name}"): address
                    for name, address in _nrt_python.c_helpers.items()})
    symbols.update({f"PyExc_{e.__name__}": id(e) for e in builtins.__dict__.values()
                    if isinstance(e, type) and issubclass(e, BaseException)})
    for name, address in symbols.items():
        ll.add_symbol(name, address)
    _REGISTERED = True


_RUNTIME = (("_helperlib", ""), ("_dynfunc", ""), ("_nrt_python", "core/runtime"))   # numba's C modules


def _runtime_modules() -> list:
    """numba's C helper modules (_helperlib, _dynfunc, _nrt_python): numba's own when it is
    imported, else loaded from its folder on their own, without numba's package (whose
    import costs ~0.3 s). A library loaded twice is one library: the addresses are the same."""
    import importlib.machinery
    import importlib.util
    import sys

    if "numba" in sys.modules:
        from numba import _dynfunc, _helperlib
        from numba.core.runtime import _nrt_python
        return [_helperlib, _dynfunc, _nrt_python]
    root = Path(importlib.util.find_spec("numba").origin).parent
    modules = []
    for name, folder in _RUNTIME:
        path = next((root / folder).glob(f"{name}.*.so"), None) or next((root / folder).glob(f"{name}.*.pyd"))
        loader = importlib.machinery.ExtensionFileLoader(name, str(path))
        module = importlib.util.module_from_spec(importlib.util.spec_from_file_location(name, path, loader=loader))
        loader.exec_module(module)
        modules.append(module)
    return modules


def _process_symbol(name: str) -> int:
    """The address of a function the process has loaded (the Python C API, libm), or 0."""
    try:
        return ctypes.cast(getattr(ctypes.CDLL(None), name), ctypes.c_void_p).value or 0
    except AttributeError:
        return 0
