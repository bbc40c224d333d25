"""Thin command-line front end over the library; every command is a module here with ``register``."""
