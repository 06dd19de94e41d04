"""flowdir's web app: ``flowdir serve`` → the calculator page and the JSON API.

>>> from flowdir.web import create_app   # doctest: +SKIP
>>> app = create_app(data_dir="/tmp/flowdir-data")   # doctest: +SKIP
"""

from .app import create_app

__all__ = ["create_app"]
