"""The compiled kernel of the 3-D chain (``chain3d.c``), and its selection.

:mod:`flexrobot.robot3d.model` stays the readable reference; ``chain3d.c`` holds the same
equations in C: the kinematic recursion (paper 3, Eqs. 3, 7, 10, 13), the virtual points,
M = Σ CᵀC and h = Σ Cᵀγ, K q_e, the input matrix Q* (Eqs. 27, 78), q̇ = B(q) v (Eqs. 41b,
76a–d), the Cholesky solve for v̇ (Eqs. 57, 76e–l), whole RK4 and DOP853-fixed steps, and the
plant's per-step outputs. ``setup.py`` builds it into the plain shared library ``_chain3d.so``
(a C ABI, no ``Python.h``), with the SHA-256 of ``chain3d.c`` compiled in and checked here.

Selection (:func:`select`, called by :class:`~flexrobot.robot3d.model.ChainModel`) follows
:func:`flexrobot.kernel.select`: ``FLEXROBOT_KERNEL``, ``FLEXROBOT_REQUIRE_KERNEL``, the
``kernel=`` argument and :class:`~flexrobot.kernel.KernelFallbackWarning`. The kernel covers
the paper's model with locked velocities; a chain with foreshortening (geometric stiffening)
or prescribed hinge motion runs on numpy (as a stiffened planar model does).

Errors: when the library reports a failure (a mass matrix not positive definite, an Euler-type
D matrix at its singularity), the same evaluation is repeated with the numpy reference, which
raises the reference's exception and message; a whole step that fails returns None, so
:class:`~flexrobot.numerics.integrator.Stepper` repeats it in its Python loop and reports the
failure as for the numpy model.

Calls hold the GIL (a :class:`ctypes.PyDLL`); each kernel object marshals through buffers of its
own and returns copies, so one model serves one thread at a time (every FMU instance builds its
own). A model with a kernel cannot be deep-copied or pickled (ctypes refuses the handle); use
:meth:`~flexrobot.robot3d.model.ChainModel.reference` for a numpy twin.
"""

from __future__ import annotations

import ctypes
import sys
from pathlib import Path

import numpy as np

from flexrobot.kernel import _DOP853, KernelUnavailable, choose, open_checked
from flexrobot.robot3d.rotations import euler_D

__all__ = ["Chain3DKernel", "select", "load", "status", "library_path", "bundle_files", "ABI_VERSION",
           "LIBRARY_NAME", "SOURCE_NAME"]

#: the C library's ``fr3_abi_version()`` this module speaks
ABI_VERSION = 1
#: the layout format of :meth:`Chain3DKernel._layout` (``chain3d.c``'s ``FORMAT``)
_FORMAT = 1
_HERE = Path(__file__).resolve().parent
LIBRARY_NAME = "_chain3d.dll" if sys.platform == "win32" else "_chain3d.so"
SOURCE_NAME = "chain3d.c"
_H_SIZE, _B_SIZE, _G_SIZE = 24, 12, 16

_lib = None
_lib_error: str | None = None
_loaded = False


def library_path() -> Path:
    """Where the compiled library is looked for: ``_chain3d.so`` beside this file."""
    return _HERE / LIBRARY_NAME


def load():
    """The loaded library (a :class:`ctypes.PyDLL`), or None; the cause of a failure is kept
    for :func:`status`. Loads once per process."""
    global _lib, _lib_error, _loaded
    if _loaded:
        return _lib
    _loaded = True
    lib, _lib_error = open_checked(library_path(), _HERE / SOURCE_NAME, "fr3", ABI_VERSION)
    if lib is None:
        return None
    try:
        lib.fr3_max_nv.restype = ctypes.c_int
        lib.fr3_new.restype = ctypes.c_void_p
        lib.fr3_new.argtypes = [ctypes.c_int, ctypes.c_void_p, ctypes.c_int, ctypes.c_void_p]
        lib.fr3_free.restype = None
        lib.fr3_free.argtypes = [ctypes.c_void_p]
        for name in ("fr3_mass_h", "fr3_vdot", "fr3_qdot", "fr3_rhs", "fr3_outputs", "fr3_step", "fr3_ee"):
            getattr(lib, name).restype = ctypes.c_int      # hot paths: no argtypes (prebuilt c_void_p)
    except (OSError, AttributeError) as exc:
        _lib_error = f"{library_path()} cannot be loaded: {exc}"
        return None
    _lib = lib
    return lib


def status() -> dict:
    """``{"compiled": bool, "path": str, "reason": str | None}`` of this process's library."""
    lib = load()
    return {"compiled": lib is not None, "path": str(library_path()), "reason": _lib_error}


def bundle_files() -> dict[str, Path]:
    """The files a bundled copy of :mod:`flexrobot.kernel` needs for the 3-D chain: the
    library and the source its SHA-256 check reads (``{name: path}``).

    Raises
    ------
    KernelUnavailable
        The library is missing, stale or does not load: it cannot be bundled.
    """
    if load() is None:
        raise KernelUnavailable(f"the compiled 3-D chain kernel cannot be bundled: {_lib_error}")
    return {LIBRARY_NAME: library_path(), SOURCE_NAME: _HERE / SOURCE_NAME}


def _unsupported(model) -> str | None:
    if model._stiff:
        return "foreshortening (geometric stiffening) runs on the numpy model"
    if model.prescribed:
        return "prescribed hinge motion runs on the numpy model"
    return None


def select(model, kernel: str | None = None) -> "Chain3DKernel | None":
    """The compiled kernel for ``model`` (a :class:`~flexrobot.robot3d.model.ChainModel`), or
    None for its numpy reference, by the rules of :func:`flexrobot.kernel.select`.

    Parameters
    ----------
    model : ChainModel
        The 3-D chain whose precomputed constants the kernel copies.
    kernel : {None, "compiled", "numpy"}
        None: the environment decides (``FLEXROBOT_KERNEL``, ``FLEXROBOT_REQUIRE_KERNEL``);
        ``compiled``: the compiled kernel or a :class:`KernelUnavailable` error; ``numpy``: the
        reference, without a warning.

    Returns
    -------
    Chain3DKernel or None
        The compiled kernel, or None (with a :class:`KernelFallbackWarning` when the fallback
        was not asked for; silently for a chain the kernel does not cover: foreshortening or
        prescribed motion).

    Raises
    ------
    KernelUnavailable
        The compiled kernel is required but missing, stale or refuses the model.
    """
    return choose(kernel, "3-D chain ", "3-D chain model", lambda: (load(), _lib_error),
                  lambda lib: Chain3DKernel(model, lib), covered=lambda: _unsupported(model) is None)


def _constant_inputs(model) -> np.ndarray:
    """The constant part of ChainModel.input_matrix (nv × nu): the q-dependent blocks (an
    inertial base force, R_1ᵀ; a point torquer's (Rᵀ J_W)ᵀ) are added by the kernel."""
    ch = model.chain
    E = np.zeros((model.nv, model.nu))
    if ch.base_force_frame == "body":
        E[0:3, 0:3] = np.eye(3)
    E[3:6, 3:6] = np.eye(3)
    col = 6
    for k, hg in enumerate(ch.hinges):
        E[model.hv[k], col:col + hg.dof] = np.eye(hg.dof)
        col += hg.dof
    for b, Psi in model._torquer_maps:
        E[model.ev[b], col:col + 3] += Psi.T
        col += 3
    for b, dPsi in model._piezo_maps:
        E[model.ev[b], col:col + 2] = dPsi.T
        col += 2
    return E


class Chain3DKernel:
    """The compiled 3-D chain of one :class:`~flexrobot.robot3d.model.ChainModel`.

    Built from the model's precomputed constants (virtual points L0, ρ0, Pe; tip maps; hinge
    axes and offsets; K; the constant part of Q*), so geometry and modal data have one source.
    Methods mirror the model's and return new arrays. Construct it through :func:`select`.

    Parameters
    ----------
    model : ChainModel
        The 3-D chain (paper 3, Eqs. 57, 76), without foreshortening or prescribed motion.
    lib : ctypes.PyDLL
        The loaded library (:func:`load`).

    Raises
    ------
    KernelUnavailable
        The library refuses the model (too many bodies, velocities or inputs).
    """

    def __init__(self, model, lib):
        why = _unsupported(model)
        if why is not None:
            raise KernelUnavailable(why)
        ints, dbl = self._layout(model)
        self._ints = np.ascontiguousarray(ints, dtype=np.intc)
        self._dbl = np.ascontiguousarray(dbl, dtype=np.float64)
        h = lib.fr3_new(len(self._ints), self._ints.ctypes.data, len(self._dbl), self._dbl.ctypes.data)
        if not h:
            raise KernelUnavailable(f"fr3_new refused the model ({model.nb} bodies, nv = {model.nv}, "
                                    f"nq = {model.nq}, inputs = {model.nu}; at most nv = {lib.fr3_max_nv()})")
        self._handle = ctypes.c_void_p(h)
        self._free = lib.fr3_free
        self._lib = lib
        self.nq, self.nv, self.nu = model.nq, model.nv, model.nu
        self.nx = model.nx
        self._model = model
        self._nflex = len(model.flex)
        self._nbp = model.n_body_points
        nout = max(self.nv + 21 + 3 * self._nflex + 3 * self._nbp + 7, 18 + 6 * self.nv)
        sizes = dict(x=self.nx, u=self.nu, out=max(nout, self.nx), M=self.nv * self.nv, h=self.nv)
        block = np.zeros(sum(sizes.values()))
        self._buf, self._ptr = {}, {}
        off = 0
        for k, size in sizes.items():
            self._buf[k] = block[off:off + size]
            self._ptr[k] = ctypes.c_void_p(block.ctypes.data + 8 * off)
            off += size
        self._block = block
        self._fail = (ctypes.c_int * 2)()
        s, A, B, C = _DOP853
        self._tab = {"DOP853-fixed": (ctypes.c_int(s), ctypes.c_void_p(A.ctypes.data), ctypes.c_void_p(B.ctypes.data),
                                      ctypes.c_void_p(C.ctypes.data)),
                     "RK4": (ctypes.c_int(0), None, None, None)}
        self._x, self._u, self._out = self._buf["x"], self._buf["u"], self._buf["out"]
        self._px, self._pu, self._pout = self._ptr["x"], self._ptr["u"], self._ptr["out"]
        self._pq, self._pv = self._px, ctypes.c_void_p(self._px.value + 8 * self.nq)
        self._M = self._buf["M"].reshape(self.nv, self.nv)
        self._rhs, self._vdot, self._mh = lib.fr3_rhs, lib.fr3_vdot, lib.fr3_mass_h
        self._outputs, self._step, self._qdot = lib.fr3_outputs, lib.fr3_step, lib.fr3_qdot
        self._ee = lib.fr3_ee

    def __del__(self):
        h = getattr(self, "_handle", None)
        if h is not None and h.value:
            self._free(h)
            h.value = None

    @staticmethod
    def _layout(m):
        """(ints, doubles) of ``chain3d.c``'s model layout (see its enums)."""
        from flexrobot.robot3d.model import STATIONS

        ch = m.chain
        dbl: list[float] = []

        def put(a) -> int:
            off = len(dbl)
            dbl.extend(np.asarray(a, float).reshape(-1).tolist())
            return off

        nb = m.nb
        ints = [0] * (_H_SIZE + _B_SIZE * nb + _G_SIZE * (nb - 1))
        bax = list(m.base_axes) + [0] * (3 - len(m.base_axes))
        sign0 = float(np.sign(np.linalg.det(euler_D(m.base_axes, (0.0, 0.5, 0.0))))) if m.na == 3 else 1.0
        off_sign = put([ch.singular_tol, sign0])
        off_k = put(m._Kv)
        put(_constant_inputs(m))                        # E0 follows K
        off_ee = put(np.asarray(ch.ee_point, float))
        torq_psi = put([0.0])
        for i, (L0, R0, Pe) in enumerate(m._pts):
            b = ch.bodies[i]
            base = _H_SIZE + _B_SIZE * i
            flex = i in m.flex
            ne = m.ev[i].stop - m.ev[i].start if flex else 0
            row = [int(flex), m.eq[i].start if flex else 0, m.ev[i].start if flex else 0, ne, len(L0),
                   put(L0), put(R0), put(Pe) if flex else 0, 0, 0, 0, 0]
            if flex:
                row[8] = put(m._tip[i])                 # (5, ne): u_y, u_z, ψ_x, ψ_y, ψ_z at ℓ
                xs = np.linspace(0.0, b.length, STATIONS)
                st = m.flex[i].fields(xs)[:, 0:2]       # (S, 2, ne): u_y, u_z at the stations
                row[9] = put(st)
                row[11] = put([b.length])
            else:
                row[10] = put(np.asarray(b.com, float))
            ints[base:base + _B_SIZE] = row
        for k, (hg, hax, quasi, tipsteps) in enumerate(m._hinfo):
            base = _H_SIZE + _B_SIZE * nb + _G_SIZE * k
            axes = list(hax) + [0] * (3 - len(hax))
            sg = float(np.sign(np.linalg.det(euler_D(hax, (0.0, 0.5, 0.0))))) if quasi else 1.0
            tips = tipsteps or []
            tax = [ax for ax, _ in tips] + [0] * (3 - len(tips))
            trow = [ax + 2 for ax, _ in tips] + [0] * (3 - len(tips))   # ψ_x, ψ_y, ψ_z: rows 2, 3, 4
            ints[base:base + _G_SIZE] = [hg.dof, *axes, int(quasi), m.hq[k].start, m.hv[k].start,
                                         put(m._offsets[k]), put([sg]), len(tips), *tax, *trow]
        free = list(int(j) for j in m._free)
        torq = []
        col = 6 + sum(h.dof for h in ch.hinges)
        for b, _ in m._torquer_maps:
            torq += [int(b), col]
            col += 3
        off_free = len(ints)
        ints += free
        off_torq = len(ints)
        ints += torq
        hdr = [_FORMAT, nb, m.nq, m.nv, m.nu, m.na, int(ch.base_force_frame != "body"), *bax,
               len(free), off_free, len(torq) // 2, off_torq, m.n_body_points, off_k, off_ee, off_sign,
               STATIONS, torq_psi]
        ints[:len(hdr)] = hdr
        return ints, dbl

    # ------------------------------------------------------------------ marshalling
    def _set_x(self, x):
        if len(x) != self.nx:
            raise ValueError(f"state has {len(x)} entries, the model has nq + nv = {self.nx}")
        self._x[:] = x

    def _set_qv(self, q, v):
        if len(q) != self.nq or (v is not None and len(v) != self.nv):
            raise ValueError(f"q must have nq = {self.nq} and v nv = {self.nv} entries")
        self._x[:self.nq] = q
        if v is not None:
            self._x[self.nq:] = v

    def _set_u(self, u):
        if len(u) != self.nu:
            raise ValueError(f"input has {len(u)} entries, the model has {self.nu}")
        self._u[:] = u

    # ------------------------------------------------------------------ model functions
    def mass_matrix(self, q) -> np.ndarray:
        """M(q), nv × nv (``ChainModel.mass_matrix``).

        Parameters
        ----------
        q : ndarray (nq,)
            Coordinates (m, rad, elastic units).
        """
        self._set_qv(q, None)
        self._mh(self._handle, self._pq, None, self._ptr["M"], None)
        return self._M.copy()

    def mass_and_h(self, q, v):
        """(M(q), h(q, v)) (``ChainModel.mass_and_h``).

        Parameters
        ----------
        q : ndarray (nq,)
            Coordinates.
        v : ndarray (nv,)
            Quasi-velocities (body axes).
        """
        self._set_qv(q, v)
        self._mh(self._handle, self._pq, self._pv, self._ptr["M"], self._ptr["h"])
        return self._M.copy(), self._buf["h"].copy()

    def vdot(self, q, v, u):
        """v̇ = M⁻¹ (Q* u − h − K q_e) with locked velocities held, or None when the library
        reports a failure (the caller then evaluates the numpy reference, which raises).

        Parameters
        ----------
        q : ndarray (nq,)
            Coordinates.
        v : ndarray (nv,)
            Quasi-velocities.
        u : ndarray (nu,)
            Inputs (N, N m; paper 3, Eq. 78).
        """
        self._set_qv(q, v)
        self._set_u(u)
        if self._vdot(self._handle, self._pq, self._pv, self._pu, self._pout):
            return None
        return self._out[:self.nv].copy()

    def qdot(self, q, v):
        """q̇ = B(q) v, or None at an Euler-type singularity (the caller then evaluates the
        numpy reference, which raises with the angles and the time).

        Parameters
        ----------
        q : ndarray (nq,)
            Coordinates.
        v : ndarray (nv,)
            Quasi-velocities.
        """
        self._set_qv(q, v)
        if self._qdot(self._handle, self._pq, self._pv, self._pout):
            return None
        return self._out[:self.nq].copy()

    def derivatives(self, x, u):
        """ẋ = [q̇, v̇], or None when the library reports a failure.

        Parameters
        ----------
        x : ndarray (nq + nv,)
            State [q, v].
        u : ndarray (nu,)
            Inputs.
        """
        self._set_x(x)
        self._set_u(u)
        if self._rhs(self._handle, self._px, self._pu, self._pout):
            return None
        return self._out[:self.nx].copy()

    def outputs(self, x, u):
        """The plant outputs of ``ChainModel.outputs`` (same keys), or None when the library
        reports a failure.

        Parameters
        ----------
        x : ndarray (nq + nv,)
            State [q, v].
        u : ndarray (nu,)
            Inputs.
        """
        self._set_x(x)
        self._set_u(u)
        if self._outputs(self._handle, self._px, self._pu, self._pout):
            return None
        nv, nf, nbp = self.nv, self._nflex, self._nbp
        o = self._out
        i = nv
        out = {"q": self._x[:self.nq].copy(), "v": self._x[self.nq:].copy(), "vdot": o[:nv].copy(),
               "ee_pos": o[i:i + 3].copy(), "ee_R": o[i + 3:i + 12].reshape(3, 3).copy(),
               "ee_vel": o[i + 12:i + 15].copy(), "ee_omega": o[i + 15:i + 18].copy()}
        i += 18
        out["tip"] = o[i:i + 3 * nf].reshape(nf, 3).copy()
        i += 3 * nf
        out["body_points"] = o[i:i + 3 * nbp].reshape(nbp, 3).copy()
        i += 3 * nbp
        out["energy"] = float(o[i])
        out["p"] = o[i + 1:i + 4].copy()
        out["H"] = o[i + 4:i + 7].copy()
        return out

    def ee_kinematics(self, q, v):
        """End-effector point p (3), rotation R (3 × 3), Jacobian J (6 × nv) and
        velocity-product accelerations a (6) at v̇ = 0, inertial (``ChainModel.ee_kinematics``).

        Parameters
        ----------
        q : ndarray (nq,)
            Coordinates.
        v : ndarray (nv,)
            Quasi-velocities.
        """
        self._set_qv(q, v)
        self._ee(self._handle, self._pq, self._pv, self._pout)
        o, nv = self._out, self.nv
        return (o[0:3].copy(), o[3:12].reshape(3, 3).copy(), o[12:12 + 6 * nv].reshape(6, nv).copy(),
                o[12 + 6 * nv:18 + 6 * nv].copy())

    def whole_step(self, method: str, t0: float, x, h: float, n: int, u, name: str = "integrator"):
        """``n`` fixed sub-steps of ``h / n`` s of ``method`` (``RK4`` or ``DOP853-fixed``) from
        ``x`` with ``u`` held, in one call; the state after them, or None for a method the
        kernel does not cover or a step that fails (the Stepper then repeats it in Python and
        reports the failure as for the numpy model).

        Parameters
        ----------
        method : str
            ``RK4`` or ``DOP853-fixed``.
        t0 : float
            Time of ``x``, s (the model is autonomous with ``u`` held).
        x : ndarray (nq + nv,)
            State at ``t0``.
        h : float
            Length of the whole step, s.
        n : int
            Sub-steps.
        u : ndarray (nu,) or None
            Input held over the step (None: not covered).
        name : str
            Used in messages (unused here: failures go to the Python loop).
        """
        tab = self._tab.get(method)
        if tab is None or u is None:
            return None
        self._set_x(x)
        self._set_u(u)
        code = self._step(self._handle, tab[0], tab[1], tab[2], tab[3], self._px, self._pu,
                          ctypes.c_double(h), ctypes.c_int(n), self._pout, self._fail)
        if code:
            return None
        return self._out[:self.nx].copy()
