"""The generic theory along one periodic orbit (Sections 2-3 and Appendix A of Beck & Sakamoto).

From a control system ``z' = f(z) + g(z) u`` to the stabilizing periodic Riccati solution, for any smooth system
with a periodic orbit of the unforced dynamics:

* :mod:`~orbitlib.core.system`: ``z' = f(z) + g(z) u`` (eq. (1) [controlSys]) and the transverse form
  (eq. (4) [controlSys_transformed])
* :mod:`~orbitlib.core.orbit`: the periodic orbit of the unforced system (eq. (2) [p-orbitParameterization])
* :mod:`~orbitlib.core.frame`: Hale's moving orthonormal frame (eq. (3) [def_trafo_Hale])
* :mod:`~orbitlib.core.problem`, :mod:`~orbitlib.core.conventions`: the cost (eq. (5) [cost_new_coordinates]),
  Problem 1, time conventions
* :mod:`~orbitlib.core.hamiltonian`: ``H``, ``ubar`` and ``X_H`` (eq. (7) [hamiltoniansys]), Lemma 2
* :mod:`~orbitlib.core.linearization`: ``calH(t)`` (eq. (8) [lin_hamiltoniansys]) and its blocks
* :mod:`~orbitlib.core.monodromy`, :mod:`~orbitlib.core.floquet`: ``DPhi_H(T)``, ``M_Ham`` and their multipliers (Lemma 3, Proposition 1)
* :mod:`~orbitlib.core.riccati`: the periodic Riccati equation (eq. (11) [p1Riccati], Proposition I.1), with
  :mod:`~orbitlib.core.warp` (the nodes of an orbit with fast and slow parts)
* :mod:`~orbitlib.core.hypotheses`: stabilizability and detectability (Theorem 3, Definition I.2)
* :mod:`~orbitlib.core.hybrid`, :mod:`~orbitlib.core.hybrid_riccati`: hybrid orbits with impacts (the outlook of
  Section 7): the orbit, the saltation matrix, the transverse jump and the hybrid periodic Riccati equation
* numerical helpers: :mod:`~orbitlib.core.integrate` (CVODES), :mod:`~orbitlib.core.fourier` (periodic interpolation),
  :mod:`~orbitlib.core.newton` (bounded damped Newton), :mod:`~orbitlib.core.expressions` (CasADi conversions)

Nothing here imports from the layers above (synthesis, control, examples, paper, cli).
"""
