//! `canav run`: the live gateway (SocketCAN or candump logs + serial or logged NMEA ->
//! navigator -> CAN or a candump file, gpsd, NMEA, MQTT, /metrics).
//!
//! Loads `canav.toml`, the vehicle profile and its DBCs, the output DBC and the navigator
//! settings, checks them all before touching a socket (`--check` stops there), then runs the
//! service on a tokio runtime until SIGINT/SIGTERM, and exits 0 after a graceful shutdown
//! (queue drained, state saved). See `deploy/README.md`.

use std::io::IsTerminal;
use std::path::PathBuf;

use anyhow::{Context, Result};
use canav::canout::{CanOutConfig, CanOutput};
use canav::config::ServiceConfig;
use canav::dbc::Dbc;
use canav::gnss::NmeaParser;
use canav::nav::NavConfig;
use canav::service::{self, Parts};
use canav::vehicle::{VehicleDecoder, VehicleProfile};

/// Arguments of `canav run`.
#[derive(clap::Args)]
pub struct Args {
    /// Service configuration (TOML; see config/canav.toml).
    #[arg(long, short, default_value = "config/canav.toml")]
    pub config: PathBuf,
    /// Validate the configuration, profile and DBCs, print a summary, and exit.
    #[arg(long)]
    pub check: bool,
    /// Worker threads of the runtime (the navigator runs on one; I/O tasks share the rest).
    #[arg(long, default_value_t = 2)]
    pub threads: usize,
    /// Never transmit on any CAN bus (same as `[output] listen_only = true`).
    #[arg(long)]
    pub listen_only: bool,
}

pub fn run(args: Args) -> Result<()> {
    // Colour only on a terminal: journald, `2> file` and pipes get plain text.
    let _ = tracing_subscriber::fmt()
        .with_ansi(std::io::stderr().is_terminal())
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info")),
        )
        .with_writer(std::io::stderr)
        .try_init();

    let mut cfg = ServiceConfig::from_file(&args.config)?;
    cfg.output.listen_only |= args.listen_only;
    cfg.check_output_iface()
        .map_err(anyhow::Error::msg)
        .with_context(|| format!("{}", args.config.display()))?;
    let profile = VehicleProfile::from_file(&cfg.vehicle)
        .with_context(|| format!("vehicle profile {}", cfg.vehicle.display()))?;
    let decoder = VehicleDecoder::new(&profile).context("loading the vehicle profile's DBCs")?;
    let (mut nav_cfg, system) = NavConfig::from_table_with_system_choice(cfg.nav.clone())
        .context("[nav] is not a valid navigator configuration")?;
    // `system` absent or "auto": every aiding sensor the profile has.
    nav_cfg.system = system.unwrap_or_else(|| profile.default_system());
    // What the profile says about its sensors; the navigator checks it against GNSS.
    nav_cfg.sensors.accel_lon_gravity = profile.accel_lon_gravity();
    profile.apply_mounting(&mut nav_cfg);
    nav_cfg.validate().context("[nav]")?;
    let dbc = Dbc::from_file(&cfg.output.dbc)
        .with_context(|| format!("output DBC {}", cfg.output.dbc.display()))?;
    let canout = CanOutput::new(
        dbc,
        CanOutConfig {
            bus: cfg.output.iface.as_str().into(),
            rates: cfg.output.rates,
            ids: cfg.output.ids.clone(),
            faults: cfg.faults,
            system: nav_cfg.system,
        },
    )?;
    if cfg.output.enabled {
        let dbcs = profile
            .buses
            .iter()
            .map(|b| {
                let path = profile.dbc_path(b);
                Dbc::from_file(&path)
                    .map(|d| (b.name.as_str(), path.display().to_string(), d))
                    .with_context(|| format!("input DBC {}", path.display()))
            })
            .collect::<Result<Vec<_>>>()?;
        let inputs: Vec<_> = dbcs
            .iter()
            .map(|(bus, path, dbc)| service::tx_safety::InputDbc {
                bus,
                path: path.clone(),
                dbc,
            })
            .collect();
        let out_dbc = Dbc::from_file(&cfg.output.dbc)
            .with_context(|| format!("output DBC {}", cfg.output.dbc.display()))?;
        service::tx_safety::check(&canout, &out_dbc, &inputs)
            .map_err(anyhow::Error::msg)
            .with_context(|| format!("{}: unsafe CAN output", args.config.display()))?;
    }
    if let Some(m) = cfg.mqtt.as_mut() {
        m.set_vehicle(&profile.vehicle.name);
    }
    let profile_buses: Vec<&str> = decoder.bus_names().collect();
    for c in cfg.can.iter().filter(|c| c.iface.is_some()) {
        if !profile_buses.contains(&c.bus_name()) {
            tracing::warn!(iface = %c.label(), bus = c.bus_name(), "the vehicle profile has no bus of this name; its frames will be counted as unknown");
        }
    }
    if args.check {
        println!("config {}: ok", args.config.display());
        println!(
            "  vehicle profile {} (buses: {})",
            cfg.vehicle.display(),
            profile_buses.join(", ")
        );
        let timing = cfg.input_timing().map_err(anyhow::Error::msg)?;
        for c in &cfg.can {
            match (&c.iface, &c.log) {
                (Some(i), _) => println!(
                    "  input {i} as bus {}{}",
                    c.bus_name(),
                    if c.fd { " (CAN FD)" } else { "" }
                ),
                (None, Some(p)) => println!("  input log {} ({timing:?})", p.display()),
                (None, None) => {}
            }
        }
        match &cfg.gnss {
            Some(g) => match (&g.device, &g.log) {
                (Some(d), _) => println!("  gnss {} at {} baud", d.display(), g.baud),
                (None, Some(p)) => println!("  gnss log {}", p.display()),
                (None, None) => {}
            },
            None => println!("  gnss: none"),
        }
        if let Some(p) = cfg.output.log.as_ref().filter(|_| cfg.output.enabled) {
            println!(
                "  output to candump log {} as bus {}",
                p.display(),
                cfg.output.iface
            );
        }
        if let Some(g) = &cfg.gpsd {
            println!("  gpsd protocol on {} at {} Hz", g.bind, g.rate_hz);
        }
        if let Some(n) = &cfg.nmea_out {
            let tcp = n.bind.map(|b| b.to_string()).unwrap_or("-".into());
            let pty = n.pty.as_ref().map(|p| p.display().to_string());
            println!(
                "  NMEA out tcp {tcp} pty {} at {} Hz",
                pty.unwrap_or("-".into()),
                n.rate_hz
            );
        }
        if let Some(m) = &cfg.mqtt {
            println!("  MQTT {} topic {} at {} Hz", m.url, m.topic, m.rate_hz);
        }
        if cfg.output.enabled && cfg.output.listen_only && cfg.output.log.is_none() {
            println!("  output: listen-only (nothing is transmitted)");
        } else if cfg.output.enabled {
            println!(
                "  output ceiling {} frames/s (hard limit)",
                cfg.output.max_frames_per_s
            );
            for (name, id, ext) in canout.message_ids() {
                println!(
                    "  output {} {name} id {id:#X}{}",
                    cfg.output.iface,
                    if ext { " (extended)" } else { "" }
                );
            }
        } else {
            println!("  output: disabled");
        }
        println!(
            "  system {}, state dir {}, metrics http://{}",
            nav_cfg.system.as_str(),
            cfg.state.dir.display(),
            cfg.metrics.bind
        );
        return Ok(());
    }
    let parser = NmeaParser::new(cfg.gnss.as_ref().and_then(|g| g.date()));
    let nav = canav::nav::Pipeline::new(nav_cfg);

    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(args.threads.max(1))
        .enable_all()
        .build()
        .context("starting the tokio runtime")?;
    rt.block_on(async {
        let running = service::start(
            &cfg,
            Parts {
                nav,
                decoder,
                parser,
                canout: Some(canout),
            },
        )
        .await?;
        tracing::info!(config = %args.config.display(), "canav running");
        service::termination_signal().await;
        running.shutdown();
        let summary = running.wait().await?;
        tracing::info!(
            frames_in = summary.frames_in,
            solutions = summary.solutions,
            frames_out = summary.frames_out,
            frames_not_sent = summary.frames_not_sent,
            state_saves = summary.state_saves,
            "canav stopped"
        );
        anyhow::Ok(())
    })
}
