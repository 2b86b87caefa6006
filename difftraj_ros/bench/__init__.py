"""Benchmarks of the package: every one is a `difftraj bench` command (nothing else imports this layer)."""
