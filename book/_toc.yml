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
  - caption: The paper's examples
    chapters:
      - file: notebooks/09_example_mass_spring
      - file: notebooks/10_example_satellite
  - caption: Reproducibility
    chapters:
      - file: reproducibility
      - file: notebooks/errata
  - caption: Reference
    chapters:
      - file: api
      - file: bibliography
