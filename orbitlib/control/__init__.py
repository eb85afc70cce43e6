"""Optimal-control tools: plants, closed-loop simulation and direct collocation, for any transverse system.

* :mod:`~orbitlib.control.plant`: the dynamics a controller acts on, in its own coordinates, with the cost
* :mod:`~orbitlib.control.simulate`: closed loops of the linear PRE feedback or any state feedback, with their cost
* :mod:`~orbitlib.control.collocation`: the finite-horizon optimal control problem by direct collocation (IPOPT)
* :mod:`~orbitlib.control.pointwise`: the exact derivatives of the trapezoidal and Hermite-Simpson NLPs, point by point
* :mod:`~orbitlib.control.shooting`: the cost-to-go by multiple shooting on the Hamiltonian system
  (eq. (7) [hamiltoniansys]), the stable-manifold route to the optimum
* :mod:`~orbitlib.control.certificate`: the infinite-horizon optimum from a finite-horizon one, with a certified bound
* :mod:`~orbitlib.control.costs`: one comparison of the costs from a state (linear, optimal, a given feedback)
* :mod:`~orbitlib.control.hybrid_loop`: a hybrid system (a walker) in closed loop with the hybrid Riccati feedback
* :mod:`~orbitlib.control.hybrid_collocation`: a hybrid system's optimal cost, by multi-phase collocation with free
  impact times, certified

Imports only :mod:`orbitlib.core` (and the errors and tools).
"""
