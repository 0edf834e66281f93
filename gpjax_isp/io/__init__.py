"""Reading and writing: contact files (:mod:`.contacts`), meshes (:mod:`.meshes`) and
atomic writes (:mod:`.files`, the one way the project writes a file)."""
