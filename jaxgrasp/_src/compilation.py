"""Compilation: float64 inside our calls, kernels compiled once per shape and timed apart.

jaxgrasp turns on float64 only inside its own calls (jax.enable_x64), so importing it does not
change a user's other JAX code. Every kernel is compiled ahead of time once per shape; the cache
makes a new seed, object of the same size or batch of the same size reuse the executable.

With the persistent cache on (the command turns it on), a kernel's traced program is kept on disk
too (jax.export, under traced/ in the cache folder): tracing and lowering our kernels took 0.07
to 0.5 s each in a new process, about 1.2 s of a 200-restart `jaxgrasp synth`, and JAX's own
cache, which skips only the XLA compile, needs the traced program for its key. The file's name
hashes what the trace depends on: jaxgrasp's source, JAX's version, the backend, the x64 flag,
the kernel, its static arguments and its arguments' shapes and dtypes.
"""

from __future__ import annotations

import concurrent.futures
import functools
import hashlib
import importlib.machinery
import importlib.util
import os
import sys
import threading
import time

import jax
from jax import export

_EXECUTABLES = {}
_LOADING = {}  # key -> Future of the executable a thread is making now
_LOCK = threading.Lock()  # guards both dicts and the two lists below
# Wall time during which some call waited for an executable (two threads waiting on one
# compile count it once), read by the driver to report compiling apart; and the calls waiting
# now, since when.
_COMPILE_SECONDS = [0.0]
_WAITING = [0, 0.0]
_TRACED_FOLDER = [None]  # where traced kernels are kept; set by enable_persistent_cache


def persistent_folder() -> str | None:
    """The persistent cache's folder, or None when it is off (what else may be kept there, such
    as an object's swap blocks, is kept only when it is on)."""
    return None if _TRACED_FOLDER[0] is None else os.path.dirname(_TRACED_FOLDER[0])


def compile_seconds() -> float:
    """Seconds this process has waited for kernels to compile so far (wall time during which
    a call waited; a kernel loaded in the background before it was needed adds nothing)."""
    return _COMPILE_SECONDS[0]


def cache_folder() -> str:
    """jaxgrasp's cache folder: $JAXGRASP_CACHE, else $XDG_CACHE_HOME/jaxgrasp, else
    ~/.cache/jaxgrasp (compiled and traced kernels, the convex pieces of simulated meshes, the
    swap blocks of large objects)."""
    return os.environ.get("JAXGRASP_CACHE") or os.path.join(
        os.environ.get("XDG_CACHE_HOME") or os.path.expanduser("~/.cache"), "jaxgrasp"
    )


def enable_persistent_cache(path: str | os.PathLike | None = None) -> str | None:
    """Keeps compiled kernels on disk, so a second identical run compiles nothing.

    The command turns it on. A library user may call it too; it changes JAX's global settings.

    Args:
      path: the cache folder; default $JAXGRASP_CACHE, else $XDG_CACHE_HOME/jaxgrasp, else
        ~/.cache/jaxgrasp.
    Returns:
      The folder used, or None when it cannot be created (the run goes on without a cache).

    Examples:
      >>> import jaxgrasp as jg
      >>> folder = jg.enable_persistent_cache()
    """
    path = os.fspath(cache_folder() if path is None else path)
    try:
        os.makedirs(path, exist_ok=True)
    except OSError:
        return None  # a read-only home: run without the cache
    jax.config.update("jax_compilation_cache_dir", path)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
    _TRACED_FOLDER[0] = os.path.join(path, "traced")
    return path


def traced_tree(cls):
    """Class decorator: a NamedTuple that a kernel takes or returns, registered so that its
    traced program can be written (jax.export names every container type it meets)."""
    export.register_namedtuple_serialization(
        cls, serialized_name=f"{cls.__module__}.{cls.__qualname__}"
    )
    return cls


@functools.cache
def source_digest() -> str:
    """A hash of every source file of jaxgrasp: a traced kernel depends on its helpers and
    constants, wherever they are defined."""
    here = os.path.dirname(os.path.abspath(__file__))
    digest = hashlib.sha256()
    for name in sorted(os.listdir(here)):
        if name.endswith(".py"):
            with open(os.path.join(here, name), "rb") as f:
                digest.update(name.encode() + b"\0" + f.read())
    return digest.hexdigest()


def _traced_path(jitted, static, args):
    leaves, tree = jax.tree_util.tree_flatten(args)
    code = getattr(getattr(jitted, "__wrapped__", jitted), "__code__", None)
    key = repr(
        (
            source_digest(),
            jax.__version__,
            jax.default_backend(),
            jax.config.jax_enable_x64,
            getattr(jitted, "__module__", ""),
            getattr(jitted, "__qualname__", repr(jitted)),
            code and (os.path.basename(code.co_filename), code.co_firstlineno),  # lambdas
            static,
            str(tree),
            [(a.shape, str(a.dtype), bool(getattr(a, "weak_type", False))) for a in leaves],
        )
    )
    name = hashlib.sha256(key.encode()).hexdigest()[:40] + ".jaxexport"
    return os.path.join(_TRACED_FOLDER[0], name)


def _lower(jitted, static, args):
    """jitted lowered for args: from its traced program on disk when the cache is on and holds
    it, else traced now (and written, when the cache is on)."""
    if _TRACED_FOLDER[0] is None or not all(hasattr(a, "shape") for a in jax.tree.leaves(args)):
        return jitted.lower(*static, *args)
    path = _traced_path(jitted, static, args)
    try:
        with open(path, "rb") as f:
            return jax.jit(export.deserialize(bytearray(f.read())).call).lower(*args)
    except Exception:  # absent, unreadable or from another build: trace it again
        pass
    try:
        exported = export.export(jitted, platforms=[jax.default_backend()])(*static, *args)
        payload = exported.serialize()
    except Exception:  # something jax.export does not take (a type not registered, an effect)
        return jitted.lower(*static, *args)
    try:
        os.makedirs(os.path.dirname(path), exist_ok=True)
        partial = f"{path}.{os.getpid()}.{threading.get_ident()}"
        with open(partial, "wb") as f:
            f.write(payload)
        os.replace(partial, path)  # whole or not at all, also when two processes write it
    except OSError:  # a read-only cache: this run goes on from the trace in memory
        pass
    return jax.jit(exported.call).lower(*args)


def x64(fn):
    """Runs fn with jax_enable_x64 on."""

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        with jax.enable_x64(True):
            return fn(*args, **kwargs)

    return wrapper


def _key(jitted, static, args):
    # dtypes as they are: str() of one took 9 us, most of a kernel call's key (63 us for six
    # arguments against 5)
    leaves = jax.tree_util.tree_leaves(args)
    return (
        jitted,
        static,
        tuple((getattr(a, "shape", ()), getattr(a, "dtype", type(a))) for a in leaves),
    )


_LAPACK_MODULES = ("scipy.linalg.cython_blas", "scipy.linalg.cython_lapack")
_LAPACK_LOCK = threading.Lock()
_LAPACK_READY = [False]


def _lapack_ready():
    """Hands jaxlib its LAPACK before our first kernel, without `scipy.linalg`'s import.

    jaxlib takes the LAPACK routines of its CPU kernels from SciPy's two Cython modules, and
    importing those imports all of `scipy.linalg` first: 0.14-0.21 s of a command that uses no
    other part of it (loading a kept kernel asks for LAPACK whether or not the kernel calls it).
    The two modules are loaded from their files instead (0.015 s), put where jaxlib's import
    finds them for its one initialisation, and taken out again, so that a later `import
    scipy.linalg` is the ordinary one (it reuses them). Anything unexpected (another SciPy
    layout, another JAX) leaves it to jaxlib, as before."""
    with _LAPACK_LOCK:
        if _LAPACK_READY[0]:
            return
        _LAPACK_READY[0] = True
        if "scipy.linalg" in sys.modules:
            return
        placed = []
        try:
            import scipy
            from jax._src.lax import linalg  # initialize_lapack: what jax.export calls

            folder = os.path.join(os.path.dirname(scipy.__file__), "linalg")
            for name in _LAPACK_MODULES:
                stem = os.path.join(folder, name.rsplit(".", 1)[1])
                path = next(
                    stem + suffix
                    for suffix in importlib.machinery.EXTENSION_SUFFIXES
                    if os.path.exists(stem + suffix)
                )
                spec = importlib.util.spec_from_file_location(name, path)
                module = importlib.util.module_from_spec(spec)
                spec.loader.exec_module(module)
                sys.modules[name] = module
                placed.append(name)
            linalg.initialize_lapack()
        except Exception:  # jaxlib imports scipy.linalg itself when it needs it
            pass
        finally:
            for name in placed:
                sys.modules.pop(name, None)


def _executable(jitted, static, args, key):
    """The executable of key: compiled here, or waited for while another thread makes it (two
    threads meeting a new shape at once compile it once)."""
    _lapack_ready()
    with _LOCK:
        executable, pending = _EXECUTABLES.get(key), _LOADING.get(key)
        mine = executable is None and pending is None
        if mine:
            pending = _LOADING[key] = concurrent.futures.Future()
    if executable is not None:
        return executable
    if not mine:
        try:
            return pending.result()
        except Exception:  # its maker failed (a prefetch): made here, where errors are the caller's
            return _executable(jitted, static, args, key)
    try:
        executable = _given(key) or _lower(jitted, static, args).compile()
    except BaseException as error:
        with _LOCK:
            del _LOADING[key]
        pending.set_exception(error)
        raise
    with _LOCK:
        _EXECUTABLES[key] = executable
        del _LOADING[key]
    pending.set_result(executable)
    return executable


def run(jitted, *args, static=()):
    """Calls a jax.jit-ted function through a cached ahead-of-time executable.

    Args:
      jitted: a jax.jit-wrapped function whose static arguments come first, as `static`.
      args: array arguments; their shapes and dtypes key the cache.
    """
    key = _key(jitted, static, args)
    executable = _EXECUTABLES.get(key)
    if executable is None:
        _waiting(1)
        try:
            executable = _executable(jitted, static, args, key)
        finally:
            _waiting(-1)
    return executable(*args)


def _waiting(step):
    """One more (step 1) or one fewer (-1) call waiting for an executable."""
    now = time.perf_counter()
    with _LOCK:
        if _WAITING[0] == 0:
            _WAITING[1] = now
        _WAITING[0] += step
        if _WAITING[0] == 0:
            _COMPILE_SECONDS[0] += now - _WAITING[1]


def prefetch(jitted, *args, static=()):
    """Starts making run(jitted, *args, static=static)'s executable on a background thread, so
    that loading it from the persistent cache (0.15-0.3 s a kernel, most of it outside the GIL)
    or compiling it overlaps the work before it is needed. A later run with the same shapes
    takes it, or waits for it; an error is left for that run to raise. Nothing is started when
    it is made or being made already.

    Returns:
      The thread, or None.
    """
    key = _key(jitted, static, args)
    with _LOCK:
        if key in _EXECUTABLES or key in _LOADING:
            return None
    x64 = jax.config.jax_enable_x64  # the caller's: jax.enable_x64 holds per thread

    def work():
        with jax.enable_x64(x64):
            try:
                _executable(jitted, static, args, key)
            except Exception:  # run() makes it again and raises where it is called
                pass

    # Not a daemon: an interpreter that exits while XLA compiles crashes (a segfault or an
    # abort), so the exit waits for it. (The command leaves by os._exit, which waits for none.)
    thread = threading.Thread(target=work, name="jaxgrasp-prefetch")
    thread.start()
    return thread


# Executables as helper processes load them: key -> portable form (or None where it has none),
# made once in this process however many helpers get it; and, in a helper, the portable forms
# its parent gave, by (module, attribute), static and shapes, loaded when first needed.
_PORTABLE = {}
_GIVEN = {}


def _kernel_names():
    """{id of a value a jaxgrasp module names: (module, attribute)}: how a kernel is named to
    another process."""
    names = {}
    for module_name, module in list(sys.modules.items()):
        if module_name.startswith("jaxgrasp.") and module is not None:
            for attribute, value in list(vars(module).items()):
                names.setdefault(id(value), (module_name, attribute))
    return names


def portable_kernels(skip=frozenset()):
    """The executables this process holds, in a form another process of this build loads in
    about a millisecond each (jax's serialize_executable), for batching's helpers: a new helper
    compiled Algorithm 1's kernels anew, 1.0-1.3 s of the first restart it took (0.37 s of it
    the cone classification). Those in `skip` (keys already given) and those without such a
    form (a kernel no module attribute of jaxgrasp names, or one jax cannot serialise, such as
    a sort's) are left out.

    Returns:
      {key: portable}; install_kernels takes the values (the keys hold the kernels
      themselves, which do not pickle).
    """
    from jax.experimental import serialize_executable

    with _LOCK:
        held = [(key, executable) for key, executable in _EXECUTABLES.items() if key not in skip]
    names = _kernel_names() if any(key not in _PORTABLE for key, _ in held) else {}
    out = {}
    for key, executable in held:
        if key not in _PORTABLE:
            jitted, static, shapes = key
            try:
                payload = serialize_executable.serialize(executable)
                _PORTABLE[key] = (names[id(jitted)], static, shapes, payload)
            except Exception:  # unnamed, or not serialisable: the helper compiles it
                _PORTABLE[key] = None
        if _PORTABLE[key] is not None:
            out[key] = _PORTABLE[key]
    return out


def install_kernels(portable):
    """Keeps portable_kernels' executables in this process (a helper): each is loaded when a
    run first needs it, instead of being compiled; one that fails to load is compiled then."""
    with _LOCK:
        for name, static, shapes, payload in portable:
            _GIVEN[(name, static, shapes)] = payload


def _given(key):
    """key's executable from what install_kernels kept, or None."""
    if not _GIVEN:
        return None
    from jax.experimental import serialize_executable

    jitted, static, shapes = key
    name = _kernel_names().get(id(jitted))
    with _LOCK:
        payload = _GIVEN.pop((name, static, shapes), None)
    if payload is None:
        return None
    try:
        return serialize_executable.deserialize_and_load(*payload)
    except Exception:  # another build, or a payload that does not load: compiled instead
        return None
