"""Touch-and-Go: raw videos and the authors' split files → mvitac shards (``mvitac-convert tag``).

Modules: ``labels`` (category, label and split-file parsing), ``inputs`` (the raw tree as a table
of frames), ``frames`` (mp4 and extracted-JPEG sources), ``by_video`` (the leakage-free split
rule), ``convert`` (the conversion on the shared engine); the click command is in ``mvitac.cli``.
"""
