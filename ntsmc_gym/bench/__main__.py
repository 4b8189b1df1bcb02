import sys

from ntsmc_gym.bench import main

sys.exit(main())
