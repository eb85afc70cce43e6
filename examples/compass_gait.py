"""The compass-gait walker with a hip torque (Goswami, Thuilot & Espiau 1998; Drake's sign convention) as a hybrid
system file for `python -m orbitlib analyse examples/compass_gait.py`: the flow of the two legs' manipulator
equations while the swing foot is above the slope, the heel strike (angular momentum conserved, legs swapped) as
the reset. The model is orbitlib.examples.walkers.compass_gait."""
from orbitlib.examples.walkers import compass_gait

name = "compass gait (hip torque)"
n, m = 4, 1
_walker = compass_gait()
f, g = _walker.flow.f, _walker.flow.g
guard, reset = _walker.guard, _walker.reset

# a hip torque that acts: closed-loop multipliers about 0.15 per step (with Q = I, R = 1 they stay near the passive
# gait's 0.55 and the linear feedback is within 1e-3 of optimal from 1 % perturbations)
Q = [[10.0, 0.0, 0.0], [0.0, 10.0, 0.0], [0.0, 0.0, 10.0]]
R = [[0.1]]
z_guess = [-0.22, 0.32, 1.1, 0.38]  # just after a heel strike: (stance, swing, stance rate, swing rate)
period_guess = 0.73  # the flight time to the next heel strike
