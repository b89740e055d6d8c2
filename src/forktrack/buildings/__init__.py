"""Generated buildings: parametric racked warehouses (docs/warehouse.md)."""
