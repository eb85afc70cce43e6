"""A planar Hopf oscillator with a stable unit-circle limit cycle, for `python -m orbitlib analyse examples/hopf.py`."""
name = "Hopf oscillator"
n, m = 2, 1


def f(z):
    r2 = z[0] ** 2 + z[1] ** 2
    return [z[0] - z[1] - z[0] * r2, z[0] + z[1] - z[1] * r2]


def g(z):
    return [[0], [1]]


Q = [[1.0]]
R = [[1.0]]
z_guess = [1.0, 0.0]
period_guess = 6.3
