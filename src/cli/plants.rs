//! `alc plants`: list the plants running now.

use anyhow::Result;

pub fn plants() -> Result<()> {
    let list = alc_plant::ipc::list_plants()?;
    if list.is_empty() {
        outln!("no plant is running");
    }
    for p in list {
        outln!(
            "{:<24} {:<9} {:>8.0} Hz  pace {:<10} {}  pid {}",
            p.name,
            p.kind.to_string(),
            p.sample_rate_hz,
            p.pace.to_string(),
            if p.controlled { "controlled" } else { "free" },
            p.pid
        );
    }
    Ok(())
}
