"""The Van der Pol oscillator (mu = 1) as a system file for `python -m orbitlib analyse examples/vanderpol.py`.

Not in the paper; its limit cycle has a numerically computed Hale frame. The state on the orbit at phase 0 is
about (2.0086, 0); 0.1 inside it is (1.9086, 0) and 0.5 outside (2.5086, 0).
"""
name = "Van der Pol (mu = 1)"
n, m = 2, 1


def f(z):
    return [z[1], (1 - z[0] ** 2) * z[1] - z[0]]


def g(z):
    return [[0], [1]]


Q = [[1.0]]
R = [[1.0]]
z_guess = [2.0, 0.0]
period_guess = 6.6
