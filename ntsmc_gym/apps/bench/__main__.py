import sys

from ntsmc_gym.apps.bench import main

sys.exit(main())
