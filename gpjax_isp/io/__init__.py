"""Reading and writing: contact files (:mod:`.contacts`) and atomic writes (:mod:`.files`)."""
