"""The control stack: one object from poses to guarded commands, shared by every runner."""
