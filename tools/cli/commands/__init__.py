"""One module per group of subcommands; each exposes ``register(sub) -> dict[name, handler]``."""
