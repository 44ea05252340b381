"""Data package: the Drake models of drake-mm (see package.xml); no Python code is imported."""
