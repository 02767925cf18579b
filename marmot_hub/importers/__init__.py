"""`marmot import`: published raw recording layouts -> LeRobot datasets in our schema (SPEC §6)."""

from marmot_hub.importers.marmot_zenodo import import_marmot_zenodo
from marmot_hub.importers.udacity_ase22 import import_udacity_ase22

IMPORTERS = {"marmot-zenodo": import_marmot_zenodo, "udacity-ase22": import_udacity_ase22}

__all__ = ["IMPORTERS", "import_marmot_zenodo", "import_udacity_ase22"]
