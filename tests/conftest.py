"""Test-wide set-up: import flexrobot first so its BLAS thread default applies before numpy loads."""

import flexrobot  # noqa: F401  (sets OPENBLAS_NUM_THREADS=1 unless the environment chose otherwise)
