# Scripted reference (no training): turn toward the BS's previous estimate, circle at ~L_min,
# keep the start altitude offset to the target, full power.
name: pursuit
