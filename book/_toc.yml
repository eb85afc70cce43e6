# Table of contents: the book walks through the paper in order, then beyond it (notebooks are executed at build
# time). Each part's caption says which sections of the paper it holds.
format: jb-book
root: intro
parts:
  - caption: Guide
    chapters:
      - file: reading_guide
  - caption: "The paper, Sections 2-3 and Appendix A: the linear theory along the orbit"
    chapters:
      - file: notebooks/00_overview
      - file: notebooks/01_moving_frame
      - file: notebooks/02_hamiltonian
      - file: notebooks/03_monodromy
      - file: notebooks/04_periodic_riccati
  - caption: "The paper, Sections 3-5 and Appendices B-C: the invariant manifold, L and the feedback"
    chapters:
      - file: notebooks/05_continuation
      - file: notebooks/06_nhim
      - file: notebooks/07_lamination
      - file: notebooks/08_hje_feedback
  - caption: "The paper, Section 6: its two examples"
    chapters:
      - file: notebooks/09_example_mass_spring
      - file: notebooks/10_example_satellite
  - caption: "Beyond the paper: systems it does not treat"
    chapters:
      - file: notebooks/11_three_state_system
      - file: notebooks/12_your_own_system
      - file: notebooks/13_cartpole
      - file: notebooks/14_hybrid_orbits
      - file: notebooks/15_hybrid_feedback
  - caption: Reproducibility
    chapters:
      - file: reproducibility
      - file: notebooks/errata
  - caption: Reference
    chapters:
      - file: errors
      - file: api
      - file: bibliography
