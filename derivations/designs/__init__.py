"""The built-in rigs' own designs, next to their derivations.

Each module registers its designs for its rig id (:func:`avis_design.designs.base.register`);
importing this package imports them all.  The toolkit finds it through the
``avis_design.designs`` entry-point group (``pyproject.toml``), the same way it finds a
user's designs: the generic package never names a rig.
"""

import importlib
import pkgutil

for _info in pkgutil.iter_modules(__path__):
    importlib.import_module(f"{__name__}.{_info.name}")
