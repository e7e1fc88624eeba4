"""The measuring instrument: the force-closure protocol over objects, poses and touch counts
(`evaluate`), its observation cache (`cache`), the reports with Wilson intervals and paired
tests (`report`, `statistics`) and Fig. 5's plots (`figures`)."""
