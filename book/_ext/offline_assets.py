"""Sphinx extension: keep the built site free of assets loaded from the network at view time.

sphinx-thebe (always enabled by Jupyter Book 1.x) writes the address of its JavaScript bundle on a CDN into
every page, to load it when a reader clicks "launch". This book has no launch buttons and must render offline,
so the thebe scripts are removed from every page.
"""

from __future__ import annotations


def _strip_thebe(app, pagename, templatename, context, doctree):
    scripts = context.get("script_files")
    if not scripts:
        return
    kept = []
    for js in scripts:
        filename = str(getattr(js, "filename", js) or "")
        body = str(getattr(js, "attributes", {}).get("body", "")) if hasattr(js, "attributes") else ""
        if "thebe" in filename or "THEBE_JS_URL" in body:
            continue
        kept.append(js)
    context["script_files"] = kept


def setup(app):
    app.connect("html-page-context", _strip_thebe, priority=900)
    return {"parallel_read_safe": True, "parallel_write_safe": True}
