"""rl-zoo3 YAMLs of td3bc/td4bc shipped with the package (the default ``--conf-file``).

A package, so that setuptools' ``find:`` ships them as package data."""
