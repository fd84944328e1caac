import sys

from pagar_bench.cli import main

sys.exit(main())
