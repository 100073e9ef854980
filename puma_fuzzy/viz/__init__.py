"""Views: matplotlib figures and the meshcat viewer (they only read results)."""
