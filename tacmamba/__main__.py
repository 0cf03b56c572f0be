import sys  # noqa: I001 -- the three-line entry every package shares
from .cli import main
sys.exit(main())
