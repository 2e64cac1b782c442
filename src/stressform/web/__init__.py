"""``stressform serve``: the local web app (Starlette + uvicorn, the ``web`` extra).

``app.create_app`` builds the app over a workspace folder (``workspace.Workspace``), behind a token
and Host check; ``problemfile`` writes and validates the problem files it sets up; ``jobs`` runs
them one at a time through the command line. Entry point: ``app.serve``.
"""
