"""The compiled dynamics kernel of the planar model, and its numpy fallback.

:mod:`flexrobot.robot.model` stays the readable reference; this package holds the same
equations in C (``planar.c``: M = CᵀC and h = Cᵀγ over the virtual points, K q, E F, the
Cholesky solve for q̈ (paper 1, Eq. 28; paper 2, Eq. 21), whole RK4 and DOP853-fixed steps, and
the plant's per-step outputs) and the ctypes marshalling that calls it. ``setup.py`` builds
``planar.c`` into a plain shared library (``_planar.so``; a C ABI, no ``Python.h``, no Python
version tag), so any CPython 3 host on the platform can load it.

Selection
---------
:class:`~flexrobot.robot.model.RobotModel` calls :func:`select` when it is constructed:

* the compiled kernel is used whenever the library loads, is current (its embedded SHA-256 of
  ``planar.c`` matches the source beside it, when that source is present) and supports the
  model's size (N ≤ :func:`max_coordinates`);
* ``FLEXROBOT_KERNEL=numpy`` forces the numpy reference (with a
  :class:`KernelFallbackWarning`);
* a library that is missing, stale or refuses the model gives the numpy reference with a
  :class:`KernelFallbackWarning` naming the cause, unless ``FLEXROBOT_REQUIRE_KERNEL=1`` (or
  ``RobotModel(..., kernel="compiled")``), which makes it a :class:`KernelUnavailable` error;
* ``RobotModel(..., kernel="numpy")`` chooses the reference explicitly, without a warning (the
  tests compare the two).

Under Python's default warning filter the warning is shown once per process.

The DOP853-fixed tableau is scipy's (``scipy.integrate.DOP853.A``, ``B``, ``C``), read here at
import and passed to the library with every step, so the Python and the C integrators share
one source.

Calls hold the GIL (the library is loaded as a :class:`ctypes.PyDLL`): each kernel object
marshals through buffers of its own, which is then safe from several Python threads.
"""

from __future__ import annotations

import ctypes
import hashlib
import os
import sys
import warnings
from pathlib import Path

import numpy as np

from flexrobot.errors import FlexrobotError, IntegrationFailed, InvalidParameter, SingularConfiguration
from flexrobot.numerics.tableau import dop853

__all__ = ["KernelUnavailable", "KernelFallbackWarning", "PlanarKernel", "LawKernel", "select", "law_kernel", "load", "status",
           "library_path", "bundle_files", "max_coordinates", "ENV_KERNEL", "ENV_REQUIRE", "ABI_VERSION"]

#: ``numpy`` forces the fallback; ``compiled`` or unset: the compiled kernel when it loads
ENV_KERNEL = "FLEXROBOT_KERNEL"
#: ``1``: a missing compiled kernel is an error instead of a fallback
ENV_REQUIRE = "FLEXROBOT_REQUIRE_KERNEL"
#: the C library's ``fr_abi_version()`` this module speaks
ABI_VERSION = 4
KERNELS = ("compiled", "numpy")

_HERE = Path(__file__).resolve().parent
LIBRARY_NAME = "_planar.dll" if sys.platform == "win32" else "_planar.so"
SOURCE_NAME = "planar.c"

#: scipy's DOP853 tableau, C-contiguous: (stages, A (stages × stages), B, C)
_DOP853 = dop853()

_STEP_NONFINITE_DERIVATIVE, _STEP_NONFINITE_STATE, _STEP_NOT_SPD = 1, 2, 3


class KernelUnavailable(FlexrobotError, ImportError):
    """The compiled kernel was required (``FLEXROBOT_REQUIRE_KERNEL=1`` or
    ``kernel="compiled"``) but cannot be used; the message names the cause."""


class KernelFallbackWarning(RuntimeWarning):
    """The numpy reference is used instead of the compiled kernel (the message says why)."""


_lib = None
_lib_error: str | None = None
_loaded = False


def library_path() -> Path:
    """Where the compiled library is looked for: ``_planar.so`` beside this file."""
    return _HERE / LIBRARY_NAME


def _source_sha256(src: Path) -> str | None:
    try:
        return hashlib.sha256(src.read_bytes()).hexdigest()
    except OSError:
        return None


def open_checked(path: Path, source: Path, prefix: str, abi: int):
    """Load a kernel library and check it against its source: ``(ctypes.PyDLL, None)`` or
    ``(None, reason)``.

    The library must exist, answer ``<prefix>_abi_version()`` with ``abi`` and carry the
    SHA-256 of ``source`` in ``<prefix>_source_sha256()`` (a stale in-place build is refused).

    Parameters
    ----------
    path : Path
        The shared library.
    source : Path
        The C source it was built from (its absence skips the hash check: an install without
        sources).
    prefix : str
        The library's symbol prefix (``fr``, ``fr3``).
    abi : int
        The ABI version the caller speaks.

    Returns
    -------
    (ctypes.PyDLL or None, str or None)
    """
    if not path.exists():
        return None, (f"{path} is missing (no C compiler when flexrobot was installed? build it with "
                      f"'pip install -e .' or 'python setup.py build_ext --inplace')")
    try:
        lib = ctypes.PyDLL(str(path))
        version = getattr(lib, f"{prefix}_abi_version")
        sha = getattr(lib, f"{prefix}_source_sha256")
        version.restype, sha.restype = ctypes.c_int, ctypes.c_char_p
        got = version()
        if got != abi:
            return None, f"{path} speaks ABI {got}, this module speaks {abi}: rebuild it"
        built, src = sha().decode(), _source_sha256(source)
        if src is not None and built != src:
            return None, (f"{path} is stale: built from {source.name} with SHA-256 {built[:12]}, the source "
                          f"beside it is {src[:12]}; rebuild with 'pip install -e .' or "
                          f"'python setup.py build_ext --inplace'")
    except (OSError, AttributeError) as exc:
        return None, f"{path} cannot be loaded: {exc}"
    return lib, None


def load():
    """The loaded library (a :class:`ctypes.PyDLL`), or None; the cause of a failure is kept
    for :func:`status`. Loads once per process."""
    global _lib, _lib_error, _loaded
    if _loaded:
        return _lib
    _loaded = True
    lib, _lib_error = open_checked(library_path(), _HERE / SOURCE_NAME, "fr", ABI_VERSION)
    if lib is None:
        return None
    try:
        lib.fr_max_n.restype = ctypes.c_int
        lib.fr_planar_new.restype = ctypes.c_void_p
        lib.fr_planar_new.argtypes = ([ctypes.c_int] * 6 + [ctypes.c_void_p, ctypes.c_double, ctypes.c_double]
                                      + [ctypes.c_void_p] * 10 + [ctypes.c_int] + [ctypes.c_void_p] * 5)
        lib.fr_planar_free.restype = None
        lib.fr_planar_free.argtypes = [ctypes.c_void_p]
        for name in ("fr_planar_mass_h", "fr_planar_qdd", "fr_planar_rhs", "fr_planar_outputs",
                     "fr_planar_step", "fr_planar_partition"):
            getattr(lib, name).restype = ctypes.c_int      # hot paths: no argtypes (prebuilt c_void_p)
    except (OSError, AttributeError) as exc:
        _lib_error = f"{library_path()} cannot be loaded: {exc}"
        return None
    _lib = lib
    return lib


def bundle_files() -> dict[str, Path]:
    """The non-Python files a bundled copy of this package needs (FMU builds,
    :mod:`flexrobot.build`): ``{name beside __init__.py: path}``, the compiled library and the
    source its SHA-256 check reads, and those of the 3-D chain (:mod:`flexrobot.kernel.chain3d`)
    when that library is built.

    Raises
    ------
    KernelUnavailable
        The library is missing, stale or does not load: it cannot be bundled.
    """
    if load() is None:
        raise KernelUnavailable(f"the compiled kernel cannot be bundled: {_lib_error}")
    files = {LIBRARY_NAME: library_path(), SOURCE_NAME: _HERE / SOURCE_NAME}
    from flexrobot.kernel import chain3d          # the 3-D chain's library (chain3d.c), when built

    if chain3d.library_path().exists():
        files.update(chain3d.bundle_files())
    return files


def max_coordinates() -> int:
    """Largest N the compiled kernel accepts (0 when it is not loaded)."""
    lib = load()
    return int(lib.fr_max_n()) if lib is not None else 0


def status() -> dict:
    """``{"compiled": bool, "path": str, "reason": str | None}`` of this process's library."""
    lib = load()
    return {"compiled": lib is not None, "path": str(library_path()), "reason": _lib_error}


def _requested(kernel: str | None) -> tuple[str, bool, bool]:
    """(choice, required, from_env) for an explicit ``kernel`` argument or the environment."""
    require = os.environ.get(ENV_REQUIRE, "").strip() not in ("", "0")
    if kernel is not None:
        if kernel not in KERNELS:
            raise InvalidParameter("kernel", kernel, f"choose from {KERNELS}")
        return kernel, kernel == "compiled" or require, False
    env = os.environ.get(ENV_KERNEL, "").strip()
    if env in ("", "auto"):
        return "compiled", require, True
    if env not in KERNELS:
        raise InvalidParameter(ENV_KERNEL, env, f"choose from {KERNELS} (or leave it unset)")
    return env, require, True


def select(model, kernel: str | None = None) -> "PlanarKernel | None":
    """The compiled kernel for ``model`` (a :class:`~flexrobot.robot.model.RobotModel`), or
    None for its numpy reference; see the module docstring for the rules.

    Parameters
    ----------
    model : RobotModel
        The planar model whose precomputed constants the kernel copies (N ≤
        :func:`max_coordinates`).
    kernel : {None, "compiled", "numpy"}
        None: the environment decides (``FLEXROBOT_KERNEL``, ``FLEXROBOT_REQUIRE_KERNEL``);
        ``compiled``: the compiled kernel or a :class:`KernelUnavailable` error; ``numpy``: the
        reference, without a warning.

    Returns
    -------
    PlanarKernel or None
        The compiled kernel, or None for the numpy reference (with a
        :class:`KernelFallbackWarning` when the fallback was not asked for explicitly).

    Raises
    ------
    KernelUnavailable
        The compiled kernel is required but missing, stale or refuses the model, or
        ``FLEXROBOT_KERNEL=numpy`` is set together with ``FLEXROBOT_REQUIRE_KERNEL=1``.
    InvalidParameter
        ``kernel`` or ``FLEXROBOT_KERNEL`` is not one of ``compiled``, ``numpy`` (or ``auto``
        for the variable).
    """
    return choose(kernel, "", "model", lambda: (load(), _lib_error), lambda lib: PlanarKernel(model, lib))


def choose(kernel: str | None, label: str, noun: str, open_library, make, covered=lambda: True):
    """The selection rules shared by the planar and the 3-D kernels (see the module docstring).

    Parameters
    ----------
    kernel : {None, "compiled", "numpy"}
        As :func:`select`'s.
    label : str
        Inserted before "kernel" in the messages ("" or "3-D chain ").
    noun : str
        What the numpy reference is called in the messages ("model", "3-D chain model").
    open_library : callable
        ``() -> (library or None, reason or None)``.
    make : callable
        ``(library) -> kernel object``; may raise :class:`KernelUnavailable`.
    covered : callable
        ``() -> bool``: False for a model the library does not cover, which then runs on numpy
        silently.

    Returns
    -------
    object or None
        ``make(library)``, or None for the numpy reference.

    Raises
    ------
    KernelUnavailable
        The compiled kernel is required but unavailable, or ``FLEXROBOT_KERNEL=numpy`` is set
        together with ``FLEXROBOT_REQUIRE_KERNEL=1``.
    """
    choice, require, from_env = _requested(kernel)
    if choice == "numpy":
        if from_env:
            if require:
                raise KernelUnavailable(f"{ENV_KERNEL}=numpy contradicts {ENV_REQUIRE}=1")
            warnings.warn(f"flexrobot: {ENV_KERNEL}=numpy: using the numpy reference {noun}, not the "
                          f"compiled kernel", KernelFallbackWarning, stacklevel=4)
        return None
    if not covered():
        return None
    lib, reason = open_library()
    if lib is not None:
        try:
            return make(lib)
        except KernelUnavailable as exc:
            reason = str(exc)
    if require:
        raise KernelUnavailable(f"the compiled {label}kernel is required ({ENV_REQUIRE}=1 or kernel='compiled') "
                                f"but unavailable: {reason}")
    warnings.warn(f"flexrobot: compiled {label}kernel unavailable, using the numpy reference model (slower): "
                  f"{reason}", KernelFallbackWarning, stacklevel=4)
    return None


def _f64(a) -> np.ndarray:
    return np.ascontiguousarray(a, dtype=np.float64)


def _partition_blocks(M, Kfd, Ke, Ch, what: str):
    """The partition's M (n × n), Kfd (n × n_e), Ke (n_e × n_e), Ch (n × n_e) as C-contiguous
    float64, with n and n_e = n − 6; ValueError naming ``what`` if they do not fit."""
    M, Kfd, Ke, Ch = _f64(M), _f64(Kfd), _f64(Ke), _f64(Ch)
    n = M.shape[0]
    ne = n - 6
    if M.shape != (n, n) or Kfd.shape != (n, ne) or Ke.shape != (ne, ne) or Ch.shape != (n, ne):
        raise ValueError(f"{what}: M {M.shape}, Kfd {Kfd.shape}, Ke {Ke.shape}, Ch {Ch.shape} do not fit")
    return M, Kfd, Ke, Ch, n, ne


def _ADDRESS(a: np.ndarray) -> int:
    """The data address of a C-contiguous array."""
    return a.__array_interface__["data"][0]


def _capsule_address(module: str, name: str) -> int | None:
    """Address of the Fortran BLAS or LAPACK routine ``name`` that scipy itself uses
    (``scipy.linalg.cython_blas`` or ``cython_lapack``, published as PyCapsules), or None."""
    try:
        from scipy.linalg import cython_blas, cython_lapack

        cap = {"cython_blas": cython_blas, "cython_lapack": cython_lapack}[module].__pyx_capi__[name]
        api = ctypes.pythonapi
        api.PyCapsule_GetName.restype, api.PyCapsule_GetName.argtypes = ctypes.c_char_p, [ctypes.py_object]
        api.PyCapsule_GetPointer.restype = ctypes.c_void_p
        api.PyCapsule_GetPointer.argtypes = [ctypes.py_object, ctypes.c_char_p]
        return api.PyCapsule_GetPointer(cap, api.PyCapsule_GetName(cap)) or None
    except (ImportError, KeyError, AttributeError, ValueError, OSError):
        return None


class LawKernel:
    """The vibration laws' compiled pieces (:mod:`flexrobot.controllers.docking.vibration`),
    each the same steps as its numpy reference: the products by the ``dgemm`` scipy itself uses
    (its address from ``scipy.linalg.cython_blas``), the small solves by the kernel's own LU
    with partial pivoting (``small_solve``, as LAPACK's ``dgetf2``), the local guess's by
    ``cython_lapack``'s ``dgesv``:

    - :meth:`stein`: X = Acᵀ X Ac + W by Smith's doubling (``fr_stein_smith``, products by
      ``dgemm``), as ``stein_smith``: the same iteration, stopping test and product order,
      without numpy's cost per call (three 20 × 20 products per doubling, 15 doublings at
      ρ(Ac) = 0.999);
    - :meth:`newton`: the warm-started Newton–Kleinman iteration (``fr_newton_kleinman``), as
      ``dare_newton``'s loop: each step's gain (as :meth:`gain`), its Stein equation by the doubling
      above, without numpy's cost per call (about 20 µs per step);
    - :meth:`local`: the "local" warm start (``fr_local_guess``, its 4 × 4 solve by ``dgesv``),
      as ``VibrationController._local``: about 20 numpy calls on 5 × 8 arrays in one;
    - :meth:`gain`: the LQR gain (R + BᵀPB)⁻¹BᵀPA (``fr_riccati_gain``), as
      :func:`flexrobot.numerics.lqr.riccati_gain`;
    - :meth:`zoh_generator`: the design model of Eq. 56, 68 or 69 and the matrix whose
      exponential is its zero-order hold (``fr_zoh_generator``), as ``lqr_model`` followed by
      ``zoh_generator``: about 20 numpy calls on 10 × 10 blocks in one;
    - :meth:`expm`: the matrix exponential by scaling and squaring with a Padé approximant of
      degree 3 to 13 (``fr_expm``; Higham 2005), against ``scipy.linalg.expm`` (the 2009
      refinement of the same method), whose cost at 30 × 30 is mostly its Python logic;
    - :meth:`zoh_from_generator`: Â, B̂ from a ZOH generator (``fr_zoh_from_generator``): its
      blocks scaled by powers of two (exact) so that it needs no squaring, :meth:`expm`,
      unscaled, as ``vibration.zoh_from_generator`` (scipy's expm of the generator);
    - :meth:`design_zoh`: Â, B̂ of the design model in one call (``fr_design_zoh``): the
      generator, then :meth:`zoh_from_generator`.

    Use :func:`law_kernel` to get one; the instance keeps work arrays (not thread-safe: one per
    controller).

    Parameters
    ----------
    lib : ctypes.PyDLL
        The loaded planar library (:func:`load`).
    dgemm, dgesv : int
        The addresses of the Fortran ``dgemm`` and ``dgesv`` to call.
    """

    def __init__(self, lib, dgemm: int, dgesv: int):
        # function objects of their own, with argtypes: ctypes converts Python numbers and
        # addresses in C (an array's address is read from __array_interface__, 1.1 µs, or once
        # for the controller's persistent history arrays; ndarray.ctypes costs 1.8 µs each)
        i, d, p = ctypes.c_int, ctypes.c_double, ctypes.c_void_p
        self._stein = ctypes.CFUNCTYPE(i, i, p, p, d, i, p, p, p)(("fr_stein_smith", lib))
        self._local = ctypes.CFUNCTYPE(i, i, i, i, p, p, p, i, p, d, d, d, d, p, p)(("fr_local_guess", lib))
        self._newton = ctypes.CFUNCTYPE(i, i, i, p, p, p, p, p, d, i, p, p, p)(("fr_newton_kleinman", lib))
        self._gain = ctypes.CFUNCTYPE(i, i, i, p, p, p, p, p, p, p)(("fr_riccati_gain", lib))
        self._zoh = ctypes.CFUNCTYPE(i, i, i, p, p, p, p, d, p, p)(("fr_zoh_generator", lib))
        self._expm = ctypes.CFUNCTYPE(i, i, p, p, p, p)(("fr_expm", lib))
        self._dzoh = ctypes.CFUNCTYPE(i, i, i, p, p, p, p, d, p, p, p, p)(("fr_design_zoh", lib))
        self._gzoh = ctypes.CFUNCTYPE(i, i, p, p, p, p, p)(("fr_zoh_from_generator", lib))
        self._bzoh = ctypes.CFUNCTYPE(i, i, i, i, p, p, p, p, p, p, p, d, p, p)(("fr_zoh_generator_blocks", lib))
        self._dgemm = dgemm
        self._dgesv = dgesv
        self._work = np.empty(0)               # the calls' scratch space (see _scratch)
        self._work_address = 0
        self._held: dict = {}                  # id -> (array, address) of the persistent arrays

    def _scratch(self, size: int) -> int:
        """Address of a work array of at least ``size`` doubles: one per instance, grown when a
        call needs more (each call uses it only while it runs)."""
        if self._work.size < size:
            self._work = np.empty(size)
            self._work_address = _ADDRESS(self._work)
        return self._work_address

    def _address(self, a: np.ndarray) -> int:
        held = self._held.get(id(a))
        if held is None or held[0] is not a:
            held = self._held[id(a)] = (a, _ADDRESS(a))
        return held[1]

    def stein(self, Ac, W, tol: float, maxit: int) -> np.ndarray:
        """X of X = Acᵀ X Ac + W.

        Parameters
        ----------
        Ac, W : numpy.ndarray (n, n)
            The closed-loop matrix (ρ < 1) and the constant term.
        tol : float
            Stop when ‖added term‖_F ≤ tol ‖X‖_F.
        maxit : int
            Most doublings.

        Returns
        -------
        numpy.ndarray (n, n)

        Raises
        ------
        numpy.linalg.LinAlgError
            The sum diverges (ρ(Ac) ≥ 1) or has not converged in ``maxit`` doublings (the
            reference's errors).
        """
        Ac = _f64(Ac)
        W = _f64(W)
        n = Ac.shape[0]
        if Ac.shape != (n, n) or W.shape != (n, n):
            raise ValueError(f"Stein equation: Ac {Ac.shape} and W {W.shape} must be square and alike")
        X = np.empty((n, n))
        adr = _ADDRESS
        r = self._stein(n, adr(Ac), adr(W), tol, maxit, adr(X), self._scratch(3 * n * n), self._dgemm)
        if r > 0:
            return X
        if r == -3:
            raise ValueError(f"Stein equation: bad argument (n {n}, tol {tol}, maxit {maxit})")
        raise np.linalg.LinAlgError(f"Stein iteration did not converge in {maxit} doublings (ρ(A_c) ≥ 1?)")

    def newton(self, A, B, Q, R, P0, tol: float, maxit: int):
        """Newton–Kleinman steps from ``P0``: ``(P, steps)``, steps 0 when ``maxit`` steps did not
        reach ``tol`` (P the last iterate).

        Parameters
        ----------
        A, B : numpy.ndarray (n, n), (n, m)
            The discrete model Â, B̂.
        Q, R : numpy.ndarray (n, n), (m, m)
            The weights.
        P0 : numpy.ndarray (n, n)
            The warm start.
        tol : float
            Relative Frobenius norm of the Newton step at which to stop.
        maxit : int
            Most Newton steps.

        Returns
        -------
        (numpy.ndarray, int)

        Raises
        ------
        numpy.linalg.LinAlgError
            A Stein sum diverged (the guess or an iterate does not stabilize), or R + BᵀPB is
            singular.
        """
        A, B, Q, R, P0 = _f64(A), _f64(B), _f64(Q), _f64(R), _f64(P0)
        n, m = B.shape
        if A.shape != (n, n) or Q.shape != (n, n) or R.shape != (m, m) or P0.shape != (n, n):
            raise ValueError(f"Newton-Kleinman: A {A.shape}, B {B.shape}, Q {Q.shape}, R {R.shape}, "
                             f"P0 {P0.shape} do not fit")
        P = np.empty((n, n))
        adr = _ADDRESS
        r = self._newton(n, m, adr(A), adr(B), adr(Q), adr(R), adr(P0), tol, maxit, adr(P),
                         self._scratch(6 * n * n + 3 * n * m + m * m), self._dgemm)
        if r >= 0:
            return P, r
        if r == -1:
            raise np.linalg.LinAlgError("Stein iteration did not converge in 40 doublings (ρ(A_c) ≥ 1?)")
        if r == -2:
            raise np.linalg.LinAlgError("Newton-Kleinman: R + BᵀPB is singular")
        raise ValueError(f"Newton-Kleinman: bad argument (n {n}, m {m}, tol {tol}, maxit {maxit})")

    def gain(self, A, B, P, R) -> np.ndarray:
        """K = (R + BᵀPB)⁻¹BᵀPA (u = −K x).

        Parameters
        ----------
        A, B : numpy.ndarray (n, n), (n, m)
            The discrete model.
        P : numpy.ndarray (n, n)
            A Riccati solution.
        R : numpy.ndarray (m, m)
            The input weight.

        Returns
        -------
        numpy.ndarray (m, n)

        Raises
        ------
        numpy.linalg.LinAlgError
            R + BᵀPB is singular.
        """
        A, B, P, R = _f64(A), _f64(B), _f64(P), _f64(R)
        n, m = B.shape
        if A.shape != (n, n) or P.shape != (n, n) or R.shape != (m, m):
            raise ValueError(f"riccati gain: A {A.shape}, B {B.shape}, P {P.shape}, R {R.shape} do not fit")
        K = np.empty((m, n))
        adr = _ADDRESS
        r = self._gain(n, m, adr(A), adr(B), adr(P), adr(R), adr(K), self._scratch(n * m + m * m),
                       self._dgemm)
        if r == 0:
            return K
        if r == -2:
            raise np.linalg.LinAlgError("riccati gain: R + BᵀPB is singular")
        raise ValueError(f"riccati gain: bad argument (n {n}, m {m})")

    #: ``which`` of :meth:`zoh_generator`: the design models of ``lqr_model``
    DESIGN_MODELS = {"eq56": 0, "eq69": 1, "eq67": 2, "eq68": 2}

    def zoh_generator(self, M, Kfd, Ke, Ch, which: str, T: float) -> np.ndarray:
        """Z = T [[0, I, 0], [−M*⁻¹K*, −M*⁻¹C*, M*⁻¹], [0, 0, 0]] of the design model ``which``
        (``lqr_model``'s: ``eq56``, ``eq69``, else Eq. 68) built from the partition, as
        ``zoh_generator(*lqr_model(part, which), T)``; ``expm(Z)`` holds Â and B̂ (Eq. 58).

        Parameters
        ----------
        M : numpy.ndarray (n, n)
            The mass matrix at q_e = 0 (the partition's).
        Kfd : numpy.ndarray (n, n_e)
            ∂(M q̈ + h)/∂q_e, rows r then e (K_M^e + K_C^e; its first 6 rows are K_re).
        Ke : numpy.ndarray (n_e, n_e)
            K^e + K_M^e + K_C^e (the partition's ``Ke``).
        Ch : numpy.ndarray (n, n_e)
            ∂h/∂q̇_e (its rows 6… are C_e, the first 6 C_re).
        which : str
            The design model.
        T : float
            Sample period, s.

        Returns
        -------
        numpy.ndarray (3 n_e, 3 n_e)

        Raises
        ------
        numpy.linalg.LinAlgError
            M_r or M* is singular.
        """
        M, Kfd, Ke, Ch, n, ne = _partition_blocks(M, Kfd, Ke, Ch, "zoh generator")
        Z = np.empty((3 * ne, 3 * ne))
        adr = _ADDRESS
        r = self._zoh(n, self.DESIGN_MODELS.get(which, 2), adr(M), adr(Kfd), adr(Ke), adr(Ch), T, adr(Z),
                      self._dgemm)
        if r == 0:
            return Z
        if r == 1:
            raise np.linalg.LinAlgError("zoh generator: M_r or the design mass matrix is singular")
        raise ValueError(f"zoh generator: bad argument (n {n}, which {which!r}, T {T!r})")

    def expm(self, A) -> np.ndarray:
        """e^A (``fr_expm``: scaling and squaring, Padé degree 3 to 13 by the 1-norm).

        Parameters
        ----------
        A : numpy.ndarray (n, n)
            A finite square matrix (n ≤ 144).

        Returns
        -------
        numpy.ndarray (n, n)

        Raises
        ------
        numpy.linalg.LinAlgError
            The Padé denominator is singular.
        """
        A = _f64(A)
        n = A.shape[0]
        if A.shape != (n, n):
            raise ValueError(f"expm: A {A.shape} is not square")
        E = np.empty((n, n))
        r = self._expm(n, _ADDRESS(A), _ADDRESS(E), self._scratch(8 * n * n), self._dgemm)
        if r >= 1000:
            raise np.linalg.LinAlgError("expm: the Padé denominator is singular")
        if r < 0:
            raise ValueError(f"expm: bad argument (n {n}, or a non-finite entry)")
        return E

    def zoh_generator_blocks(self, part: dict, which: str, T: float) -> np.ndarray:
        """:meth:`zoh_generator` from the partition's blocks (``lqr_model``'s dict: ``Mr``,
        ``Mre``, ``Me``, ``Ce``, ``Cre``, ``Ke``, ``Kre``), for any number of rigid coordinates
        (``fr_zoh_generator_blocks``; the 3-D out-of-plane law's).

        Parameters
        ----------
        part : dict
            The blocks: M_r (n_r × n_r), M_re, C_re, K_re (n_r × n_e), M_e, C_e, K_e (n_e × n_e).
        which : str
            The design model.
        T : float
            Sample period, s.

        Returns
        -------
        numpy.ndarray (3 n_e, 3 n_e)

        Raises
        ------
        numpy.linalg.LinAlgError
            M_r or M* is singular.
        """
        b = {k: _f64(part[k]) for k in ("Mr", "Mre", "Me", "Ce", "Cre", "Ke", "Kre")}
        nr, ne = b["Mre"].shape
        shapes = {"Mr": (nr, nr), "Me": (ne, ne), "Ce": (ne, ne), "Cre": (nr, ne), "Ke": (ne, ne), "Kre": (nr, ne)}
        if any(b[k].shape != sh for k, sh in shapes.items()):
            raise ValueError(f"zoh generator: blocks {({k: v.shape for k, v in b.items()})} do not fit")
        Z = np.empty((3 * ne, 3 * ne))
        adr = _ADDRESS
        r = self._bzoh(nr, ne, self.DESIGN_MODELS.get(which, 2), *(adr(b[k]) for k in ("Mr", "Mre", "Me", "Ce", "Cre",
                       "Ke", "Kre")), T, adr(Z), self._dgemm)
        if r == 0:
            return Z
        if r == 1:
            raise np.linalg.LinAlgError("zoh generator: M_r or the design mass matrix is singular")
        raise ValueError(f"zoh generator: bad argument (n_r {nr}, n_e {ne}, which {which!r}, T {T!r})")

    def zoh_from_generator(self, Z, overwrite: bool = False):
        """(Â, B̂) from the ZOH generator ``Z`` (``vibration.zoh_generator``'s layout): its
        blocks scaled by powers of two, :meth:`expm`, unscaled (``fr_zoh_from_generator``).

        Parameters
        ----------
        Z : numpy.ndarray (3 n_e, 3 n_e)
            T [[0, I, 0], [−M⁻¹K, −M⁻¹C, M⁻¹], [0, 0, 0]].
        overwrite : bool
            Z (C-contiguous float64) may be scaled in place instead of copied.

        Returns
        -------
        Ahat, Bhat : numpy.ndarray (2 n_e, 2 n_e), (2 n_e, n_e)

        Raises
        ------
        numpy.linalg.LinAlgError
            The Padé denominator is singular.
        """
        if not (overwrite and isinstance(Z, np.ndarray) and Z.dtype == np.float64 and Z.flags.c_contiguous):
            Z = np.array(Z, dtype=np.float64, order="C")      # a copy: the call scales it in place
        nz = Z.shape[0]
        if Z.shape != (nz, nz) or nz % 3:
            raise ValueError(f"zoh from generator: Z {Z.shape} is not 3 n_e square")
        ne = nz // 3
        Ad, Bd = np.empty((2 * ne, 2 * ne)), np.empty((2 * ne, ne))
        adr = _ADDRESS
        r = self._gzoh(ne, adr(Z), adr(Ad), adr(Bd), self._scratch(9 * nz * nz), self._dgemm)
        if r >= 0:
            return Ad, Bd
        if r == -2:
            raise np.linalg.LinAlgError("zoh from generator: the Padé denominator is singular")
        raise ValueError(f"zoh from generator: bad argument (n_e {ne}, or a non-finite entry)")

    def design_zoh(self, M, Kfd, Ke, Ch, which: str, T: float):
        """(Â, B̂) of the design model ``which`` under a zero-order hold of T, as
        ``discretize_zoh(*lqr_model(part, which), T)``: :meth:`zoh_generator`, its blocks scaled
        by powers of two, :meth:`expm`, unscaled (``fr_design_zoh``).

        Parameters
        ----------
        M, Kfd, Ke, Ch : numpy.ndarray
            The partition's blocks (see :meth:`zoh_generator`).
        which : str
            The design model.
        T : float
            Sample period, s.

        Returns
        -------
        Ahat, Bhat : numpy.ndarray (2 n_e, 2 n_e), (2 n_e, n_e)

        Raises
        ------
        numpy.linalg.LinAlgError
            M_r, M* or the Padé denominator is singular.
        """
        M, Kfd, Ke, Ch, n, ne = _partition_blocks(M, Kfd, Ke, Ch, "design zoh")
        Ad, Bd = np.empty((2 * ne, 2 * ne)), np.empty((2 * ne, ne))
        adr = _ADDRESS
        r = self._dzoh(n, self.DESIGN_MODELS.get(which, 2), adr(M), adr(Kfd), adr(Ke), adr(Ch), T, adr(Ad), adr(Bd),
                       self._scratch(90 * ne * ne), self._dgemm)
        if r >= 0:
            return Ad, Bd
        if r in (-1, -2):
            raise np.linalg.LinAlgError("design zoh: M_r, the design mass matrix or the Padé denominator is singular")
        raise ValueError(f"design zoh: bad argument (n {n}, which {which!r}, T {T!r})")

    def local(self, hu, ht, hP, m: int, k: int, u, t: float, scales, wmax: float):
        """The local guess Σ w_j P_j from the first ``m`` stored samples, or None (see
        ``VibrationController._local``).

        Parameters
        ----------
        hu : numpy.ndarray (≥ m, nu)
            Stored design accelerations (C-contiguous float64).
        ht : numpy.ndarray (≥ m,)
            Their times, s.
        hP : numpy.ndarray (≥ m, nx, nx)
            Their Riccati solutions.
        m, k : int
            Samples to search, neighbours to combine.
        u : numpy.ndarray (nu,)
            This sample's design acceleration.
        t : float
            This sample's time, s.
        scales : (float, float)
            The acceleration and time scales of the fit.
        wmax : float
            The largest Σ|w_j| accepted.

        Returns
        -------
        numpy.ndarray (nx, nx) or None
        """
        nn = hP.shape[1] * hP.shape[2]
        u = _f64(u)
        P = np.empty(hP.shape[1:])
        hold, adr = self._address, _ADDRESS
        r = self._local(m, hu.shape[1], k, hold(hu), hold(ht), hold(hP), nn, adr(u), t, scales[0], scales[1], wmax,
                        adr(P), self._dgesv)
        if r == 0:
            return P
        if r == -3:
            raise ValueError(f"local guess: bad argument (m {m}, k {k}, nu {hu.shape[1]})")
        return None


def law_kernel(kernel: str | None = None) -> "LawKernel | None":
    """A compiled :class:`LawKernel`, or None for the numpy reference.

    The planar kernel's rules (:func:`select`) decide, without a warning of its own (the
    model's kernel already warns): None when ``FLEXROBOT_KERNEL=numpy`` or ``kernel="numpy"``,
    when the library does not load, or when scipy publishes no ``dgemm`` or ``dgesv``.

    Parameters
    ----------
    kernel : {None, "compiled", "numpy"}
        As :func:`select`'s.

    Returns
    -------
    LawKernel or None

    Raises
    ------
    KernelUnavailable
        The compiled kernel is required (``kernel="compiled"`` or ``FLEXROBOT_REQUIRE_KERNEL=1``)
        but unavailable.
    """
    choice, require, _ = _requested(kernel)
    if choice == "numpy":
        return None
    lib = load()
    dgemm = _capsule_address("cython_blas", "dgemm") if lib is not None else None
    dgesv = _capsule_address("cython_lapack", "dgesv") if lib is not None else None
    if lib is None or dgemm is None or dgesv is None:
        if require:
            reason = _lib_error if lib is None else "scipy.linalg publishes no dgemm or dgesv"
            raise KernelUnavailable(f"the compiled vibration-law kernel is required but unavailable: {reason}")
        return None
    return LawKernel(lib, dgemm, dgesv)


class PlanarKernel:
    """The compiled planar model of one :class:`~flexrobot.robot.model.RobotModel`.

    Built from the model's precomputed constants (virtual-point factors, the constant part
    of C, the masks, Φ(L), the γ map Γ, K, E; with ``stiffening="foreshortening"`` also the
    arms' Y_c matrices and D(L), :mod:`flexrobot.robot.stiffening`), so geometry and modal
    data have one source. Methods mirror the model's and return new arrays. Construct it
    through :func:`select`.

    Parameters
    ----------
    model : RobotModel
        The planar model (paper 1, Eq. 28; paper 2, Eq. 21) with N ≤ :func:`max_coordinates`
        coordinates.
    lib : ctypes.PyDLL
        The loaded library (:func:`load`).

    Raises
    ------
    KernelUnavailable
        The library refuses the model (too many coordinates, virtual points, stiffened arm
        modes or inputs).
    """

    def __init__(self, model, lib):
        fs = getattr(model, "_fs", None)
        N, nA, nB, nv = model.n, model.nA, model.nB, model._nv
        if N > lib.fr_max_n():
            raise KernelUnavailable(f"model has N = {N} coordinates; the compiled kernel supports "
                                    f"N <= {lib.fr_max_n()}")
        if nv > lib.fr_max_virtual_points():
            raise KernelUnavailable(f"model has {nv} virtual points; the compiled kernel supports "
                                    f"<= {lib.fr_max_virtual_points()}")
        if fs is not None and max(nA, nB) > lib.fr_max_stiffened_arm_modes():
            raise KernelUnavailable(f"stiffened model has {max(nA, nB)} modes on one arm (nA = {nA}, "
                                    f"nB = {nB}); the compiled kernel's foreshortening supports <= "
                                    f"{lib.fr_max_stiffened_arm_modes()} per arm")
        self.n, self.nu = N, len(model.input_names)
        self._lib = lib
        self._body_forces = bool(model._body_forces)
        keep = dict(
            ox=_f64(model._ox), rowbody=np.ascontiguousarray(model._rowbody, dtype=np.intc),
            l0=_f64(model._L0big), cconst=_f64(model._Cconst2), mask=_f64(model._mask),
            phila=_f64(model._phiLA), philb=_f64(model._phiLB), lphit=_f64(model._LphiTbig),
            gmap=_f64(model._gammamap), k=_f64(model._K), e=_f64(model._E))
        #: foreshortening (stiffening.py): the arms' rows, Y_c (rows × n_k × n_k) and D(L)
        self.stiffened = fs is not None
        if self.stiffened:
            rA, rB = model._rows[1], model._rows[2]
            keep.update(arm_rows=np.array([rA.start, rA.stop - rA.start, rB.start, rB.stop - rB.start],
                                          dtype=np.intc),
                        y_a=_f64(fs[1].Y), y_b=_f64(fs[2].Y), dl_a=_f64(fs[1].DL), dl_b=_f64(fs[2].DL))
        a = {k: v.ctypes.data for k, v in keep.items()}
        h = lib.fr_planar_new(N, nA, nB, nv, self.nu, int(self._body_forces), a["ox"],
                              float(model._hy), float(model.params.ee_length), a["rowbody"], a["l0"],
                              a["cconst"], a["mask"], a["phila"], a["philb"], a["lphit"], a["gmap"],
                              a["k"], a["e"], int(self.stiffened), a.get("arm_rows"), a.get("y_a"),
                              a.get("y_b"), a.get("dl_a"), a.get("dl_b"))
        if not h:
            raise KernelUnavailable(f"fr_planar_new refused the model (N = {N}, nA = {nA}, nB = {nB}, "
                                    f"virtual points = {nv}, inputs = {self.nu}, stiffening = "
                                    f"{getattr(model, 'stiffening', 'none')})")
        self._handle = ctypes.c_void_p(h)
        self._free = lib.fr_planar_free
        # marshalling buffers, one block; ctypes pointers built once (the calls take them as is)
        n2, nu = 2 * N, self.nu
        sizes = dict(x=n2, u=nu, slope=nu, out=max(n2, N + 15), qext=N, M=N * N, h=N)
        block = np.zeros(sum(sizes.values()))
        self._buf = {}
        self._ptr = {}
        off = 0
        for k, size in sizes.items():
            self._buf[k] = block[off:off + size]
            self._ptr[k] = ctypes.c_void_p(block.ctypes.data + 8 * off)
            off += size
        self._block = block
        self._fail = (ctypes.c_int * 2)()
        self._tab = {"DOP853-fixed": _DOP853}
        self._tab_ptr = {m: (ctypes.c_int(s), ctypes.c_void_p(A.ctypes.data), ctypes.c_void_p(B.ctypes.data),
                             ctypes.c_void_p(C.ctypes.data)) for m, (s, A, B, C) in self._tab.items()}
        self._tab_ptr["RK4"] = (ctypes.c_int(0), None, None, None)
        self._x, self._u, self._out = self._buf["x"], self._buf["u"], self._buf["out"]
        self._M = self._buf["M"].reshape(N, N)
        self._hb = self._buf["h"]
        self._px, self._pu, self._pout = self._ptr["x"], self._ptr["u"], self._ptr["out"]
        self._pq, self._pqd = self._px, ctypes.c_void_p(self._px.value + 8 * N)
        self._rhs, self._qdd, self._mh = lib.fr_planar_rhs, lib.fr_planar_qdd, lib.fr_planar_mass_h
        self._outputs, self._step = lib.fr_planar_outputs, lib.fr_planar_step
        self._partition = lib.fr_planar_partition
        d, p = ctypes.c_double, ctypes.c_void_p
        self._jac = ctypes.CFUNCTYPE(ctypes.c_int, p, p, p, p, d, ctypes.c_int, p)(("fr_planar_jacobian", lib))
        ne = N - 6
        self._part = {"M": np.zeros((N, N)), "h0": np.zeros(N), "K": np.zeros((N, ne)), "Ch": np.zeros((N, ne)),
                      "in": np.zeros(18)}
        self._part_ptr = {k: ctypes.c_void_p(v.ctypes.data) for k, v in self._part.items()}
        self._model = model

    def __del__(self):
        h = getattr(self, "_handle", None)
        if h is not None and h.value:
            self._free(h)
            h.value = None

    # ------------------------------------------------------------------ marshalling
    def _set_x(self, x):
        if len(x) != 2 * self.n:
            raise ValueError(f"state has {len(x)} entries, the model has 2N = {2 * self.n}")
        self._x[:] = x

    def _set_qqd(self, q, qd):
        N = self.n
        if len(q) != N or (qd is not None and len(qd) != N):
            raise ValueError(f"q and qd must have N = {N} entries")
        self._x[:N] = q
        if qd is not None:
            self._x[N:] = qd

    def _set_u(self, u):
        if len(u) != self.nu:
            raise ValueError(f"input has {len(u)} entries, the model has {self.nu}")
        self._u[:] = u

    def _singular(self, info, q, t):
        M = self.mass_matrix(q)
        with np.errstate(all="ignore"):
            cond = np.linalg.cond(M) if np.all(np.isfinite(M)) else float("nan")
        return SingularConfiguration(f"mass matrix not positive definite (compiled kernel, Cholesky "
                                     f"info={info}); condition number {cond:.3g}", t)

    # ------------------------------------------------------------------ model functions
    def mass_matrix(self, q) -> np.ndarray:
        """M(q), N × N (``RobotModel.mass_matrix``).

        Parameters
        ----------
        q : ndarray (N,)
            Generalized coordinates (the seed's order; rad and m).
        """
        self._set_qqd(q, None)
        self._mh(self._handle, self._pq, None, self._ptr["M"], None)
        return self._M.copy()

    def mass_and_h(self, q, qd):
        """(M(q), h(q, q̇)) (``RobotModel.mass_and_h``).

        Parameters
        ----------
        q : ndarray (N,)
            Generalized coordinates (the seed's order; rad and m).
        qd : ndarray (N,)
            Their rates.
        """
        self._set_qqd(q, qd)
        self._mh(self._handle, self._pq, self._pqd, self._ptr["M"], self._ptr["h"])
        return self._M.copy(), self._hb.copy()

    def partition(self, qr, qdr, acc_r, fd_step: float):
        """The vibration controller's partitioned model at q = [q_r, 0], q̇ = [q̇_r, 0]
        (:func:`flexrobot.controllers.docking.vibration.partition`, paper 2 Eqs. 22–24).

        Parameters
        ----------
        qr, qdr : array_like (6,)
            Rigid coordinates (m, rad) and their rates.
        acc_r : array_like (6,)
            The rigid accelerations in d_r and K (m/s², rad/s²).
        fd_step : float
            The q_e step of the central differences of K (> 0).

        Returns
        -------
        M : ndarray (N, N)
            M(q).
        h0 : ndarray (N,)
            h(q, q̇).
        Kfd : ndarray (N, n_e)
            ∂(M [q̈_r; 0] + h)/∂q_e by central differences (exact up to round-off).
        Ch : ndarray (N, n_e)
            ∂h/∂q̇_e, closed form.
        """
        b = self._part["in"]
        b[0:6], b[6:12], b[12:18] = qr, qdr, acc_r
        p = self._part_ptr
        pin = p["in"].value
        info = self._partition(self._handle, p["in"], ctypes.c_void_p(pin + 48), ctypes.c_void_p(pin + 96),
                               ctypes.c_double(fd_step), p["M"], p["h0"], p["K"], p["Ch"])
        if info:
            raise ValueError(f"fd_step must be > 0, not {fd_step!r}")
        d = self._part
        return d["M"].copy(), d["h0"].copy(), d["K"].copy(), d["Ch"].copy()

    def qdd(self, q, qd, F, t=None, Qext=None) -> np.ndarray:
        """q̈ = M⁻¹ (E F + Q_ext − h − K q) (``RobotModel.qdd``).

        Parameters
        ----------
        q : ndarray (N,)
            Generalized coordinates (the seed's order; rad and m).
        qd : ndarray (N,)
            Their rates.
        F : ndarray (n_inputs,)
            Inputs (N, N m).
        t : float, optional
            Time, s (messages only).
        Qext : ndarray (N,), optional
            Extra generalized forces.
        """
        self._set_qqd(q, qd)
        self._set_u(F)
        pext = None
        if Qext is not None:
            if len(Qext) != self.n:
                raise ValueError(f"Qext must have N = {self.n} entries")
            self._buf["qext"][:] = Qext
            pext = self._ptr["qext"]
        info = self._qdd(self._handle, self._pq, self._pqd, self._pu, pext, self._pout)
        if info:
            raise self._singular(info, self._x[:self.n].copy(), t)
        return self._out[:self.n].copy()

    def jacobian(self, t, x, u, eps: float = 1e-6, Qext=None, central: bool = True) -> np.ndarray:
        """∂ẋ/∂x by finite differences of q̈ (``RobotModel.jacobian``: the same steps, in one call).

        Parameters
        ----------
        t : float
            Time, s (messages only).
        x : ndarray (2N,)
            State [q, q̇].
        u : ndarray (n_inputs,)
            Inputs, held.
        eps : float
            Relative step: d = eps max(1, |x_j|).
        Qext : ndarray (N,), optional
            Extra generalized forces.
        central : bool
            Central differences (else forward).

        Returns
        -------
        ndarray (2N, 2N)
        """
        N = self.n
        self._set_x(x)
        self._set_u(u)
        pext = None
        if Qext is not None:
            if len(Qext) != N:
                raise ValueError(f"Qext must have N = {N} entries")
            self._buf["qext"][:] = Qext
            pext = self._ptr["qext"].value
        J = np.empty((2 * N, 2 * N))
        info = self._jac(self._handle, self._px.value, self._pu.value, pext, eps, 1 if central else 0,
                         _ADDRESS(J))
        if info:
            raise self._singular(info, self._x[:N].copy(), t)
        return J

    def derivatives(self, t, x, u) -> np.ndarray:
        """ẋ = [q̇, q̈] (``RobotModel.derivatives``).

        Parameters
        ----------
        t : float
            Time, s (messages only: the model is autonomous).
        x : ndarray (2N,)
            State [q, q̇].
        u : ndarray (n_inputs,)
            Input vector F (N, N m; paper 2, Eq. 18 / paper 1, Eqs. 19-24).
        """
        self._set_x(x)
        self._set_u(u)
        info = self._rhs(self._handle, self._px, self._pu, self._pout)
        if info:
            raise self._singular(info, self._x[:self.n].copy(), t)
        return self._out[:2 * self.n].copy()

    def outputs(self, t, x, u, diagnostics: bool = True) -> dict:
        """The plant outputs (``RobotModel.outputs``: same keys, same meaning); the drawing
        points and the momentum (``diagnostics``) come from the numpy model.

        Parameters
        ----------
        t : float
            Time, s (messages only: the model is autonomous).
        x : ndarray (2N,)
            State [q, q̇].
        u : ndarray (n_inputs,)
            Input vector F (N, N m; paper 2, Eq. 18 / paper 1, Eqs. 19-24).
        diagnostics : bool
            Also the drawing points and the momentum (else those keys are None).
        """
        N = self.n
        self._set_x(x)
        self._set_u(u)
        info = self._outputs(self._handle, self._px, self._pu, self._pout)
        if info:
            raise self._singular(info, self._x[:N].copy(), t)
        q, qd = self._x[:N].copy(), self._x[N:].copy()
        o = self._out[N:N + 15].tolist()
        if diagnostics:
            bx, by = self._model.body_points(q)
            px, py, hz = self._model.momentum(q, qd)
        else:
            bx = by = px = py = hz = None
        out = {
            "q": q, "qd": qd, "qdd": self._out[:N].copy(),
            "xe": o[0], "ye": o[1], "thetae": o[2], "xe_dot": o[3], "ye_dot": o[4], "thetae_dot": o[5],
            "u12": o[6], "u23": o[7], "u12_dot": o[8], "u23_dot": o[9], "u12_ddot": o[10], "u23_ddot": o[11],
            "body_x": bx, "body_y": by, "energy": o[12], "px": px, "py": py, "hz": hz,
        }
        if self.stiffened:
            out["a12"], out["a23"] = o[13], o[14]      # tip shortenings −½ηᵀD(L)η [m]
        return out

    def whole_step(self, method: str, t0: float, x, h: float, n: int, u, name: str = "integrator",
                   slope=None):
        """``n`` fixed sub-steps of ``h / n`` s of ``method`` (``RK4`` or ``DOP853-fixed``) from
        state ``x`` at ``t0`` with input ``u`` held, or ramped as u(t) = u + (t − t0) ``slope``
        (``input_hold = first``), in one call; the state after them, or None for a method the
        kernel does not cover. Failures raise what
        :class:`~flexrobot.plant.integrator.Stepper` raises for the same step:
        :class:`IntegrationFailed` (non-finite derivative or state, with the sub-step) or
        :class:`SingularConfiguration` (a mass matrix not positive definite).

        Parameters
        ----------
        method : str
            ``RK4`` or ``DOP853-fixed``.
        t0 : float
            Time of ``x``, s.
        x : ndarray (2N,)
            State [q, q̇] at ``t0``.
        h : float
            Length of the whole step, s.
        n : int
            Sub-steps.
        u : ndarray (n_inputs,) or None
            Input held over the step (None: not covered, returns None).
        name : str
            Used in messages.
        slope : ndarray (n_inputs,) or None
            du/dt over the step [input units per s]; None holds ``u``. The stage inputs are
            computed as :meth:`flexrobot.fmi.continuous.ContinuousSlave._ramped` computes them,
            so the compiled step and the Python loop see the same inputs bit for bit.
        """
        tab = self._tab_ptr.get(method)
        if tab is None or u is None:
            return None
        self._set_x(x)
        self._set_u(u)
        pslope = None
        if slope is not None:
            if len(slope) != self.nu:
                raise ValueError(f"input slope has {len(slope)} entries, the model has {self.nu}")
            self._buf["slope"][:] = slope
            pslope = self._ptr["slope"]
        code = self._step(self._handle, tab[0], tab[1], tab[2], tab[3], self._px, self._pu, pslope,
                          ctypes.c_double(t0), ctypes.c_double(h), ctypes.c_int(n), self._pout, self._fail)
        if code == 0:
            return self._out[:2 * self.n].copy()
        i, info = self._fail[0], self._fail[1]
        dt = h / n
        t = t0 + i * dt
        if code == _STEP_NONFINITE_DERIVATIVE:
            raise IntegrationFailed(f"{name} ({method}): non-finite derivative at t = {t:.9g} s", t0)
        if code == _STEP_NONFINITE_STATE:
            raise IntegrationFailed(f"{name} ({method}): state became non-finite at sub-step "
                                    f"{i + 1}/{n} (dt = {dt:.3g} s)", t)
        if code == _STEP_NOT_SPD:
            raise SingularConfiguration(f"mass matrix not positive definite (compiled kernel, Cholesky "
                                        f"info={info}) in sub-step {i + 1}/{n}", t)
        raise IntegrationFailed(f"{name} ({method}): compiled step refused its arguments "
                                f"(h = {h!r}, n = {n!r})", t0)
