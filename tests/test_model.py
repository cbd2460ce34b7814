"""The sympy derivation against the closed forms printed in the design (symbolic identities)."""

from __future__ import annotations

import pytest
import sympy as sp

from acrobot_ocp.model import _lagrangian_physical, derive, physical_symbols


@pytest.fixture(scope="module")
def m():
    return derive()


@pytest.fixture(scope="module")
def sym(m):
    """The symbols the printed forms are written in."""
    c1, c2, c3, c4, c5, g, b1, b2 = m.constants
    z1, z2, p1, p2 = m.z
    return dict(c1=c1, c2=c2, c3=c3, c4=c4, c5=c5, g=g, b1=b1, b2=b2, z1=z1, z2=z2, p1=p1, p2=p2)


def _printed_D(s):
    cq = sp.cos(s["z2"])
    return sp.Matrix(
        [
            [s["c1"] + s["c2"] + 2 * s["c3"] * cq, s["c2"] + s["c3"] * cq],
            [s["c2"] + s["c3"] * cq, s["c2"]],
        ]
    )


def _printed_V(s):
    return s["c4"] * s["g"] * sp.cos(s["z1"]) + s["c5"] * s["g"] * sp.cos(s["z1"] + s["z2"])


def _printed_chi(s):
    # (D^-1 p)_2 written out by hand: det D = c1 c2 - c3^2 cos^2 q2.
    cq = sp.cos(s["z2"])
    num = -(s["c2"] + s["c3"] * cq) * s["p1"] + (s["c1"] + s["c2"] + 2 * s["c3"] * cq) * s["p2"]
    return num / (s["c1"] * s["c2"] - s["c3"] ** 2 * cq**2)


def _zero(expr) -> bool:
    return sp.simplify(expr) == 0


def test_inertia_matrix_equals_printed(m, sym):
    diff = m.D - _printed_D(sym)
    assert diff.shape == (2, 2)
    assert all(_zero(e) for e in diff)
    assert m.D.free_symbols <= {sym[k] for k in ("c1", "c2", "c3", "z2")}


def test_potential_equals_printed(m, sym):
    assert _zero(m.V - _printed_V(sym))


def test_passive_output_equals_printed(m, sym):
    assert _zero(m.chi - _printed_chi(sym))
    # chi is qdot2 = f2, and also dE/dp2 (so grad_p4 S = chi, used by transversality).
    assert _zero(m.chi - m.f[1])
    assert _zero(m.chi - m.grad_S[3])


def test_inverse_inertia(m):
    assert all(_zero(e) for e in (m.D * m.Dinv - sp.eye(2)))


def test_hamiltonian_equals_energy(m, sym):
    """H(q, p) = 1/2 p^T D^-1 p + V with the printed D and V equals the derived E, and the
    Lagrangian energy T(qdot) + V at qdot = D^-1 p is the same number."""
    p = sp.Matrix([sym["p1"], sym["p2"]])
    D = _printed_D(sym)
    H = (p.T * D.inv() * p)[0] / 2 + _printed_V(sym)
    assert _zero(m.E - H)
    qdot = D.inv() * p
    assert _zero(m.E - ((qdot.T * D * qdot)[0] / 2 + _printed_V(sym)))
    assert _zero(m.Ehat - (m.E - (sym["c4"] + sym["c5"]) * sym["g"]))
    assert _zero(m.S - (m.Ehat + m.eps))


def test_vector_field_is_hamiltonian(m, sym):
    """Without damping f = (dH/dp, -dH/dq) for the printed H; with damping pdot gains -B qdot."""
    p = sp.Matrix([sym["p1"], sym["p2"]])
    D = _printed_D(sym)
    H = (p.T * D.inv() * p)[0] / 2 + _printed_V(sym)
    qdot = D.inv() * p
    want = [
        sp.diff(H, sym["p1"]),
        sp.diff(H, sym["p2"]),
        -sp.diff(H, sym["z1"]) - sym["b1"] * qdot[0],
        -sp.diff(H, sym["z2"]) - sym["b2"] * qdot[1],
    ]
    assert all(_zero(a - b) for a, b in zip(m.f, want, strict=True))
    assert m.b == sp.Matrix([0, 0, 0, 1])
    assert _zero((m.zdot - m.f - m.b * m.u).norm())


def test_passivity_without_damping(m, sym):
    """dE/dt = grad E . (f + b u) = chi u when b1 = b2 = 0."""
    undamped = {sym["b1"]: 0, sym["b2"]: 0}
    grad_E = sp.Matrix([m.E]).jacobian(m.z)
    dEdt = (grad_E * (m.f + m.b * m.u))[0].subs(undamped)
    assert _zero(dEdt - m.chi * m.u)


def test_passivity_with_damping(m, sym):
    """dE/dt = chi u - b1 qdot1^2 - b2 qdot2^2 with viscous joint damping."""
    grad_E = sp.Matrix([m.E]).jacobian(m.z)
    dEdt = (grad_E * (m.f + m.b * m.u))[0]
    qd1, qd2 = m.f[0], m.f[1]
    assert _zero(dEdt - (m.chi * m.u - sym["b1"] * qd1**2 - sym["b2"] * qd2**2))


def test_derivatives_are_those_of_the_expressions(m):
    assert m.jac_f.shape == (4, 4) and m.hess_S.shape == (4, 4) and m.lam_f_zz.shape == (4, 4)
    assert all(_zero(e) for e in (m.jac_f - m.f.jacobian(m.z)))
    assert all(_zero(e) for e in (m.grad_S - sp.Matrix([m.E]).jacobian(m.z).T))
    assert all(_zero(e) for e in (m.hess_S - m.grad_S.jacobian(m.z)))
    assert all(_zero(e) for e in (m.hess_S - m.hess_S.T))
    lam_jac = (m.lam.T * m.jac_f).T  # d(lam^T f)/dz as a column
    assert all(_zero(e) for e in (m.lam_f_zz - lam_jac.jacobian(m.z)))
    assert all(_zero(e) for e in (m.lam_f_zz - m.lam_f_zz.T))
    # f does not depend on the momentum-free coordinate z1 in its first two rows.
    assert all(sp.diff(m.f[i], m.z[0]) == 0 for i in (0, 1))


def test_equilibrium_energies(m, sym):
    c4, c5, g = sym["c4"], sym["c5"], sym["g"]
    want = {
        "E_dd": (-c4 - c5) * g,
        "E_du": (-c4 + c5) * g,
        "E_ud": (c4 - c5) * g,
        "E_uu": (c4 + c5) * g,
    }
    assert set(m.equilibrium_energies) == set(want)
    for key, value in want.items():
        assert _zero(m.equilibrium_energies[key] - value), key
    assert _zero(m.E_uu - want["E_uu"])
    for key, (a1, a2, p1, p2) in m.equilibria.items():
        point = {sym["z1"]: a1, sym["z2"]: a2, sym["p1"]: p1, sym["p2"]: p2}
        assert all(_zero(fi.subs(point)) for fi in m.f), key
        assert _zero(m.E.subs(point) - want[f"E_{key}"]), key


def test_constants_rewrite_is_faithful(m, sym):
    """D and V in c1..c5, with the definitions of c1..c5 substituted back, are the kinematic
    D and V in the physical parameters (the change of parameters loses nothing)."""
    s = physical_symbols()
    back = {
        sym["c1"]: s["m1"] * s["lc1"] ** 2 + s["m2"] * s["l1"] ** 2 + s["I1"],
        sym["c2"]: s["m2"] * s["lc2"] ** 2 + s["I2"],
        sym["c3"]: s["m2"] * s["l1"] * s["lc2"],
        sym["c4"]: s["m1"] * s["lc1"] + s["m2"] * s["l1"],
        sym["c5"]: s["m2"] * s["lc2"],
    }
    D_phys, V_phys, _ = _lagrangian_physical()
    assert all(_zero(e) for e in (m.D.subs(back) - D_phys))
    assert _zero(m.V.subs(back) - V_phys)


def test_derive_is_cached_and_free_symbols(m, sym):
    assert derive() is m
    allowed = set(m.constants) | set(m.z) | {m.u, m.eps} | set(m.lam)
    assert m.f.free_symbols <= allowed - {m.u, m.eps} - set(m.lam)
    assert m.lam_f_zz.free_symbols <= allowed - {m.u, m.eps}


def test_derivation_cache_round_trip_and_rebuild_on_a_damaged_entry(tmp_path, m):
    from acrobot_ocp.model import (
        cached_derivation,
        derivation_count,
        derivation_key,
        load_entry,
        store_entry,
    )

    key = derivation_key()
    path = tmp_path / f"derivation_{key}.pickle"
    store_entry(path, key, m)
    before = derivation_count()
    read = cached_derivation(tmp_path)
    assert derivation_count() == before  # read from disk, not derived
    assert read.f == m.f and read.lam_f_zz == m.lam_f_zz and read.E == m.E
    assert read.equilibrium_energies == m.equilibrium_energies

    # An entry of another key (stale code or versions) or with damaged bytes is not used.
    assert load_entry(path, "another key") is None
    data = bytearray(path.read_bytes())
    data[len(data) // 2] ^= 0xFF
    path.write_bytes(bytes(data))
    assert load_entry(path, key) is None
    rebuilt = cached_derivation(tmp_path)
    assert derivation_count() == before + 1
    assert rebuilt.f == m.f
    assert isinstance(load_entry(path, key), type(m))  # replaced by a good entry


def test_derivation_cache_skips_an_unwritable_directory(tmp_path, m):
    from acrobot_ocp.model import load_entry, store_entry

    blocker = tmp_path / "file"
    blocker.write_text("not a directory")
    store_entry(blocker / "entry.pickle", "k", m)  # no exception: the cache is optional
    assert load_entry(blocker / "entry.pickle", "k") is None
