"""Published split files (data, versioned). Installed as the package ``mvitac.splits``."""
