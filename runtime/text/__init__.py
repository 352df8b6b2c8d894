"""Text: prompt -> anatomical scripts (offline splitter, optional LLM) and frozen MiniLM
sentence embeddings.
"""
