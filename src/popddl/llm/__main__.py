import sys

from popddl.llm.cli import main

sys.exit(main())
