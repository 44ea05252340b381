"""Where the drake-mm models live and how a Drake Parser finds them."""

from importlib import resources
from pathlib import Path

from pydrake.multibody.parsing import Parser

PACKAGE_NAME = "drake_mm_models"


def models_dir() -> Path:
    """The folder of the ``drake_mm_models`` Drake package (``models/`` in the repository)."""
    return Path(str(resources.files(PACKAGE_NAME)))


def add_package(parser: Parser) -> None:
    """Registers ``package://drake_mm_models`` with a parser (idempotent)."""
    package_map = parser.package_map()
    if not package_map.Contains(PACKAGE_NAME):
        package_map.AddPackageXml(str(models_dir() / "package.xml"))
