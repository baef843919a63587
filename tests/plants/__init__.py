"""Plants defined by the tests only: each one file with a ``MODEL``, as a user would write it."""
