"""The paper's steps as plain array functions, each with a thin node declaration.

Every module here is imported by the engine's registry (``graph.registry``); a module declares
its nodes with :func:`graph.node.declare` and its file writers with :func:`graph.registry.writer`.

Files have one module per kind, holding its readers and writers: :mod:`nodes.imageio` (maps
and images), :mod:`nodes.mesh_io` (meshes) and :mod:`nodes.table_io` (tables, written only).
Each registers the writers of its value types by type and extension; the engine writes an
output with the writer registered for its port's type and its file's extension
(docs/contributing.md, "Adding a file format").
"""
