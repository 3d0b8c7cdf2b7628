"""The built-in bench scenarios, one TOML file each."""
