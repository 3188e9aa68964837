"""The operator console in the browser: a live session's (``motorlab run --monitor``) and a
whole study's (``motorlab monitor STUDY``); see ``docs/console.md``.

The session and engine rooms never import this room; it reads sessions through their
observer hook (:class:`motorlab.session.runner.SessionObserver`) and studies through their
manifests and trial files.
"""
