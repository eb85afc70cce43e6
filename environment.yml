# conda/mamba environment for orbit-companion: the same packages and versions as requirements.txt
# (tests/project/test_environment.py checks that the two files agree).
#   mamba env create -f environment.yml && conda activate orbit-companion && pip install -e . --no-deps
name: orbit-companion
channels:
  - conda-forge
dependencies:
  - python=3.11
  - numpy=2.4.6
  - scipy=1.17.1
  - slycot=0.7.1
  - casadi=3.8.2
  - pandas=3.1.2
  - matplotlib=3.11.2
  - tqdm=4.70.1
  - joblib=1.6.0
  - platformdirs=4.15.0
  - dask=2026.11.0
  - distributed=2026.11.0
  - jupyter-book=1.0.4.post1
  - ipykernel=7.4.0
  - nbclient=0.11.0
  - nbformat=5.11.1
  - pyyaml=6.0.4
  - jupyterlab=4.7.0
  - pytest=9.2.0
  - pytest-xdist=3.9.0
  - hypothesis=6.173.2
  - selenium=4.51.0
  - import-linter=2.17
  - numpydoc=1.11.0
  - setuptools=84.2.1
  - wheel=0.48.0
  - pip
  - pip:
      - sphinx-mathjax-offline==0.0.2
