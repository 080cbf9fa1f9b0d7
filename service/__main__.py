"""``python -m service serve|query``: the service's subcommands without the ``collocate`` CLI."""

import sys

from service.cli import main

if __name__ == "__main__":
    sys.exit(main())
