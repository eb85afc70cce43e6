"""The Rayleigh oscillator as a system file for `python -m orbitlib analyse examples/rayleigh.py`."""
name = "Rayleigh oscillator"
n, m = 2, 1


def f(z):
    return [z[1], -z[0] + (1 - z[1] ** 2) * z[1]]


def g(z):
    return [[0], [1]]


Q = [[1.0]]
R = [[1.0]]
z_guess = [0.0, 1.2]
period_guess = 6.6
