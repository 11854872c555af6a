"""What the algorithms share: replay buffers, exploration noise, env adapters, checkpoints, demonstrations,
callbacks, runtime settings and probe envs. Import the modules themselves (this package imports nothing)."""
