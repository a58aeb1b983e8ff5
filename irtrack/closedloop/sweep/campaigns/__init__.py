"""The built-in campaigns of irtrack-sweep, one TOML file each (a package so that they install)."""
