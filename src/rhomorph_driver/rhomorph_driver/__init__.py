"""Radio gateway link for RhoMorph modules: wire protocol, serial link, driver nodes and fake hardware."""
