"""Built-in scenarios of the world (TOML data files; schema in docs/world.md)."""
