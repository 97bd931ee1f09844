"""Entry point of the optimiser process: ``python -m densevo.slam._worker_main`` (see
:mod:`densevo.slam.worker`; a module of its own so that running it does not import the module
it runs a second time)."""

import sys

from densevo.slam.worker import main

if __name__ == "__main__":
    sys.exit(main())
