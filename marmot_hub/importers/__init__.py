"""`marmot import`: published raw recording layouts -> LeRobot datasets in our schema (SPEC §6).

Each layout imports into a case study's schema (its camera shape and actions); `--case-study`
overrides the layout's default."""

from marmot_hub.importers.marmot_zenodo import import_marmot_zenodo
from marmot_hub.importers.udacity_ase22 import import_udacity_ase22

IMPORTERS = {"marmot-zenodo": import_marmot_zenodo, "udacity-ase22": import_udacity_ase22}
DEFAULT_CASE_STUDY = {"marmot-zenodo": "leorover", "udacity-ase22": "dave2"}

__all__ = ["DEFAULT_CASE_STUDY", "IMPORTERS", "import_marmot_zenodo", "import_udacity_ase22"]
