"""Sub-commands of the savgs CLI, one module each."""
