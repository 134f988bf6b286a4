"""Where things are: the working tree this package was installed from (an editable install) and the
package folder itself. Every path to ``data/``, ``notebooks/``, ``results/``, ``docs/`` or ``data_stubs/``
starts here."""
from pathlib import Path

PACKAGE = Path(__file__).resolve().parent   # humous_lite/
REPO = PACKAGE.parent                       # the working tree: notebooks/, data/, results/, docs/
