"""The simplest walking model (Garcia, Chatterjee, Ruina & Coleman 1998, slope 0.009) with a hip torque, as a hybrid
system file for `python -m orbitlib analyse examples/simplest_walker.py`. Its massless legs make the heel strike
forget a transverse direction: the transverse jump Pi is singular, there is no Hamiltonian monodromy, and the hybrid
Riccati equation is solved by the backward sweep. Time in units of sqrt(l / g); z = (theta, phi, theta', phi')."""
import casadi as ca

name = "simplest walker (hip torque)"
n, m = 4, 1
_slope = 0.009


def f(z):
    theta, phi, dtheta = z[0], z[1], z[2]
    ddtheta = ca.sin(theta - _slope)
    return [z[2], z[3], ddtheta, ca.sin(phi) * (dtheta ** 2 - ca.cos(theta - _slope)) + ddtheta]


def g(z):
    return [[0.0], [0.0], [0.0], [1.0]]


def guard(z):
    return ca.fmax(2 * z[0] - z[1], z[0])  # heel strike at phi = 2 theta after mid-stance (theta < 0)


def reset(z):
    c = ca.cos(2 * z[0])
    return [-z[0], -2 * z[0], c * z[2], c * (1 - c) * z[2]]


Q = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]
R = [[1.0]]
z_guess = [0.2, 0.4, -0.2, -0.0158]
period_guess = 3.8
