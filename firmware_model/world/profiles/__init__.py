"""Built-in error profiles of the world (TOML data files; schema in docs/world.md)."""
