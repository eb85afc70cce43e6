# Table of contents: the book walks through the paper in order (notebooks are executed at build time).
format: jb-book
root: intro
parts:
  - caption: Guide
    chapters:
      - file: reading_guide
  - caption: The paper, computed
    chapters:
      - file: notebooks/00_overview
      - file: notebooks/01_moving_frame
      - file: notebooks/02_hamiltonian
      - file: notebooks/03_monodromy
      - file: notebooks/04_periodic_riccati
  - caption: Beyond the paper
    chapters:
      - file: notebooks/05_continuation
      - file: notebooks/06_nhim
      - file: notebooks/07_lamination
      - file: notebooks/08_hje_feedback
  - caption: The paper's examples
    chapters:
      - file: notebooks/09_example_mass_spring
      - file: notebooks/10_example_satellite
      - file: notebooks/11_three_state_system
  - caption: Your own system
    chapters:
      - file: notebooks/12_your_own_system
      - file: notebooks/13_cartpole
  - caption: Reproducibility
    chapters:
      - file: reproducibility
      - file: notebooks/errata
  - caption: Reference
    chapters:
      - file: errors
      - file: api
      - file: bibliography
