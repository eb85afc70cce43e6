"""The paper's reproduction: its two examples, the registry of printed numbers, Tables 1-2, Figs. 2-6, the errata
and Sections 3-5 run end to end per case.

* :mod:`~orbitlib.paper.systems`: the mass-spring (Section 6.1) and the satellite (Section 6.2), printed and derived
* :mod:`~orbitlib.paper.registry`: every printed number, with a tolerance; :mod:`~orbitlib.paper.providers`: orbitlib's
  value for each; :mod:`~orbitlib.paper.report`: the verdicts
* :mod:`~orbitlib.paper.tables`, :mod:`~orbitlib.paper.trajectories`, :mod:`~orbitlib.paper.costmap`: Tables 1-2,
  the trajectories of Figs. 2-5 and cost-ratio maps
* :mod:`~orbitlib.paper.errata`: the searches behind the errata page
* :mod:`~orbitlib.paper.cases`: Sections 3-5 end to end (continuation, NHIM, lamination, HJE, feedback) per case
* :mod:`~orbitlib.paper.table_feedback`: the nonlinear feedback of Theorem 3 from the states of Tables 1-2
* :mod:`~orbitlib.paper.figures`: every figure, saved by code

This layer uses the generic ones (core, synthesis, control, examples); none of them imports it.
"""
