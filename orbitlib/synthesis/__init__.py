"""Synthesis of the nonlinear optimal feedback (Sections 3.2-5 of Beck & Sakamoto), on any orbit.

* :mod:`~orbitlib.synthesis.continuation`: the family ``Gamma(e)`` and ``M(eps)`` (Proposition 2)
* :mod:`~orbitlib.synthesis.nhim`: the splitting ``T + N^s + N^u`` and its rates (Theorems 1–2, Lemmas 5, 7)
* :mod:`~orbitlib.synthesis.lamination`: the lamination ``L`` and ``V`` on it (Proposition 3)
* :mod:`~orbitlib.synthesis.feedback`: the feedback ``u(x) = ubar(x, xi(x))`` of Theorem 3 and the HJE residual
* :mod:`~orbitlib.synthesis.polynomials`, :mod:`~orbitlib.synthesis.hje_taylor`, :mod:`~orbitlib.synthesis.series`: the
  periodic power-series solution of the HJE (eq. (6) [HJE_newCordinate]) over truncated polynomial algebra
* :mod:`~orbitlib.synthesis.hybrid_series`: the same series on a hybrid orbit, closed by the value function's jump
  condition across the impact
* :mod:`~orbitlib.synthesis.controller`: the feedback as deployable C of the measured state ``z`` (phase search,
  Hale's coordinates, status codes), compiled and checked against Python
* :mod:`~orbitlib.synthesis.hybrid_controller`: the same on a hybrid orbit, its phase decided across the impact

The cost-to-go by shooting on the Hamiltonian system, a second route to the optimum, is an optimal-control tool:
:mod:`orbitlib.control.shooting`.

Imports only :mod:`orbitlib.core` (and the errors and tools).
"""
