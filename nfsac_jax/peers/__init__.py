"""Other trainers run on our tasks and written as our run folders (learning peers)."""
