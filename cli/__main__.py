import sys

from ductpaint.cli import main

sys.exit(main())
