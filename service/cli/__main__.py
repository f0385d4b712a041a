"""`python -m service.cli`: the `metarl` command."""

import sys

from service.cli.main import main

sys.exit(main())
