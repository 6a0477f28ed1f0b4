"""The live relighting view in the browser (``facerelight view``)."""
