"""python -m brickvol export STORE.bv OUT.zarr: see brickvol._bridges."""
import sys

from ._bridges import main

sys.exit(main())
