"""The rimless wheel with an ankle torque (8 spokes, slope 0.08; Drake's examples/rimless_wheel) as a hybrid system
file for `python -m orbitlib analyse examples/rimless_wheel.py`. Its passive gait is known in closed form: the
post-impact rate cot(2a) sqrt(4 (g/l) sin a sin slope) = 1.0954628396 and the multiplier cos(2a)^2 = 1/2."""
import casadi as ca

name = "rimless wheel (ankle torque)"
n, m = 2, 1
_a, _slope, _g_over_l = 3.141592653589793 / 8, 0.08, 9.81  # half-angle, slope, g / l


def f(z):
    return [z[1], _g_over_l * ca.sin(z[0])]


def g(z):
    return [[0.0], [1.0]]


def guard(z):
    return _slope + _a - z[0]  # the next spoke touches the ground at theta = slope + a


def reset(z):
    return [z[0] - 2 * _a, ca.cos(2 * _a) * z[1]]


Q = [[1.0]]
R = [[1.0]]
z_guess = [_slope - _a, 1.2]
period_guess = 0.5
