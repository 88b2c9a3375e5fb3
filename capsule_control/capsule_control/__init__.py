"""Fold-crossing controller logic (pure Python) and the controller node."""
