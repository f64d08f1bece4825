"""rl-zoo3 YAMLs of td3bc/td4bc shipped with the package (the default ``--conf-file``); a package so that setuptools ships them."""
