"""Systems the paper does not treat: a gallery for tests, notebooks and the command line.

* :mod:`~orbitlib.examples.gallery`: the Rayleigh and Van der Pol oscillators (stable limit cycles, numerically
  computed Hale frames), a 3-state system with a stable planar limit cycle and an open-loop unstable, controllable third direction
  (closed-form Hale frame), the same with a fourth, stable direction (n = 4), and an n = 2 problem whose value
  function is known in closed form;
* :mod:`~orbitlib.examples.cartpole`: the cart-pole (n = 4, m = 1, underactuated) with its pendulum swinging at a
  chosen amplitude, an orbit of a conservative system selected by its energy, momentum and centre of mass, and its
  lamination ``L`` (disk-cached);
* :mod:`~orbitlib.examples.walkers`: hybrid systems with impacts, the rimless wheel with an ankle torque (its
  passive gait in closed form) and the compass gait with a hip torque;
* :mod:`~orbitlib.examples.impact_oscillator`: the Van der Pol oscillator between walls, rigid or with a stiff
  smooth contact, and the study of the paper's smoothing conjecture on it;
* :mod:`~orbitlib.examples.oscillator_ring`: a ring of Stuart-Landau oscillators of any size, with closed-form
  references from its rotating frame (the scaling benchmark's family).

Every function is importable from here (``from orbitlib import examples; examples.cartpole_problem()``). The paper's
own examples (mass-spring, satellite) are in :mod:`orbitlib.paper.systems`.
"""

from .cartpole import (CARTPOLE_PARAMETERS, cartpole_center_of_mass, cartpole_energy, cartpole_lamination,
                       cartpole_momentum, cartpole_orbit, cartpole_problem, cartpole_system)
from .gallery import (cubic_value_problem, hopf3_problem, hopf4_problem, hopf4_system, hopf_unstable_direction_system,
                      rayleigh_system, van_der_pol_system)
from .impact_oscillator import (contact_damping, liouville_multiplier, log_slope, smoothed_walled_vdp, smoothing_study,
                                walled_vdp)
from .oscillator_ring import RingReference, ring_reference, stuart_landau_ring
from .walkers import compass_gait, rimless_wheel, rimless_wheel_reference

__all__ = ["rayleigh_system", "van_der_pol_system", "hopf_unstable_direction_system", "hopf3_problem", "hopf4_system",
           "hopf4_problem", "cubic_value_problem", "CARTPOLE_PARAMETERS", "cartpole_system", "cartpole_energy", "cartpole_momentum",
           "cartpole_center_of_mass", "cartpole_orbit", "cartpole_problem", "cartpole_lamination", "rimless_wheel",
           "rimless_wheel_reference", "compass_gait", "walled_vdp", "smoothed_walled_vdp", "contact_damping",
           "liouville_multiplier", "smoothing_study", "log_slope", "stuart_landau_ring", "ring_reference",
           "RingReference"]
