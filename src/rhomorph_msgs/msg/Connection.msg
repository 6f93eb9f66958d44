# A latched connection between two modules' connectors, in physical edge labels.
uint16 module_a
uint8 edge_a                # physical edge of module_a, 0..3
uint16 module_b
uint8 edge_b                # physical edge of module_b, 0..3
