import sys  # noqa: I001
from .cli import main
sys.exit(main())
