import sys

from semoco_motion.corpus.cli import main

sys.exit(main())
