"""The bundled data: studio layouts, clips, content and the clip catalog (data only).

``ASSETS_DIR`` is the one place that says where they are, in a checkout as in an install.
"""

from pathlib import Path
from typing import Final

ASSETS_DIR: Final = Path(__file__).resolve().parent
