import sys

from nfsac_jax.cli import main

sys.exit(main())
