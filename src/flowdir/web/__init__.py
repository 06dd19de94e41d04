"""flowdir's web app: ``flowdir serve`` → the calculator page and the JSON API.

``create_app(data_dir=...)`` builds the FastAPI application; ``flowdir serve`` runs
it with uvicorn on http://127.0.0.1:8000.
"""

from .app import create_app

__all__ = ["create_app"]
