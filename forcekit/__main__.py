import sys

from forcekit.cli import main

sys.exit(main())
