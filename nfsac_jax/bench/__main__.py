import sys

from nfsac_jax.bench import main

sys.exit(main())
