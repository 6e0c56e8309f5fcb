import sys
from pathlib import Path

TRAINING = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(TRAINING))

DATA = TRAINING / "tests" / "data"
FIXTURE = DATA / "fixture.glmd"
