"""Where the real data lies: ../shared/data beside the repository, read in place."""

from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
DATA = ROOT.parent / "shared" / "data"
INTEL = DATA / "radish" / "intel.clf.bz2"
INTEL_RELATIONS = DATA / "radish" / "intel.relations"
MIT = DATA / "radish" / "mit-csail.clf.bz2"
FR079 = DATA / "radish" / "fr079.clf.bz2"
FR079_RELATIONS = DATA / "radish" / "fr079.relations"
HOSPITAL = DATA / "radish" / "fr-clinic_robotlaser.clf.bz2"
