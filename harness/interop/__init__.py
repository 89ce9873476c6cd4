"""Running our FMUs and systems in other tools' engines (OSP libcosim)."""
