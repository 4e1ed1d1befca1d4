//! `ipmc identify`: a model from a recording (the black-box transfer function or the grey-box
//! strip with intervals).

use std::path::PathBuf;

use clap::ValueEnum;
use ipmc::ident::frf::{WelchOptions, welch_frf};
use ipmc::ident::frf_fit::{FrfFitOptions, fit_frf};
use ipmc::ident::{self, ModelOrders, dataset, oe, reduce};
use ipmc::plant::{Num, TransferFunction};

use crate::CliError;
use crate::files::check_out_path;
use crate::json::{self, finite_or_null};

#[derive(Debug, clap::Args)]
pub(crate) struct IdentifyArgs {
    /// The recording: CSV with a header; extra columns are ignored.
    #[arg(long)]
    input: PathBuf,
    /// What to fit: `tf`, a discrete transfer function of --order (uniform sampling); or
    /// `greybox`, the strip's K, τ1, β, τr with 95 % intervals, at the recording's own time
    /// stamps (uneven ones too: dropped frames), with an output offset (and --drift).
    #[arg(long, value_enum, default_value = "tf")]
    model: IdentModel,
    /// With --model greybox or ct: also fit a linear output drift.
    #[arg(long)]
    drift: bool,
    /// With --model greybox: also fit a bending resonance (frequency in Hz and damping ratio),
    /// searched below the recording's Nyquist frequency.
    #[arg(long)]
    resonance: bool,
    /// With --fit-delay: the largest delay searched (s; default a tenth of the record, at most
    /// 50 sample intervals).
    #[arg(long)]
    max_delay_s: Option<f64>,
    /// With --model greybox: the output's resolution (a camera's pixel, in the output's units,
    /// e.g. mm): each reading is treated as the interval it rounds (maximum likelihood),
    /// which removes the bias pixels give least squares.
    #[arg(long)]
    quantum: Option<f64>,
    /// With --model greybox: how the intervals treat coloured residuals: `auto` (white
    /// formula unless the residuals are coloured, then Newey–West), `white`, `newey-west`.
    #[arg(long, value_enum, default_value = "auto")]
    covariance: CovarianceFlag,
    #[command(flatten)]
    ct: CtArgs,
    /// Model order (numerator and denominator coefficients).
    #[arg(long, default_value_t = 4)]
    order: usize,
    /// Input delay in samples (1 for a strictly proper plant).
    #[arg(long, default_value_t = 1)]
    delay: usize,
    /// Reduce the identified model to this order.
    #[arg(long)]
    reduce: Option<usize>,
    /// How to reduce.
    #[arg(long, value_enum, default_value = "modal")]
    reduce_method: ReduceMethod,
    /// Name of the time column (seconds).
    #[arg(long, default_value = "t_s")]
    time_column: String,
    /// Name of the input column.
    #[arg(long, default_value = "u")]
    input_column: String,
    /// Name of the output column.
    #[arg(long, default_value = "y")]
    output_column: String,
    /// Subtract the initial level of u and y first (for a recording that does not start at 0).
    #[arg(long)]
    remove_offset: bool,
    /// The empirical frequency response (Welch: Hann window, 50 % overlap, H1 = Puy/Puu,
    /// coherence) of the recording, printed as a table (or --json: `frequency_hz`,
    /// `magnitude`, `phase_deg`, `coherence` arrays) with the fitted model's response over the
    /// same grid, instead of the fit summary. Needs uniform t_s.
    #[arg(long)]
    frf: bool,
    /// Welch segment length in samples (default: the longest power of two that leaves at
    /// least 8 averages; for a periodic input, two or more whole periods).
    #[arg(long)]
    segment: Option<usize>,
    /// Where --model tf is fitted: `time`, by output error on the simulated output (the
    /// paper's eq. 1); or `frequency`, to the empirical frequency response, coherence-weighted
    /// (Levy, Sanathanan–Koerner, Gauss–Newton).
    #[arg(long, value_enum, default_value = "time")]
    fit_domain: FitDomain,
    /// With --frf: draw the Bode figure (the empirical response as points, the model's as a
    /// line, the coherence below) to this path without extension: PATH.png and PATH.svg.
    #[arg(long, requires = "frf")]
    plot: Option<PathBuf>,
    /// Print one JSON object on stdout instead of the human summary.
    #[arg(long)]
    json: bool,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
enum FitDomain {
    /// Output error in time (eq. 1).
    Time,
    /// Weighted least squares on the empirical frequency response.
    Frequency,
}

/// The recording as a uniformly sampled dataset, or a one-line refusal naming why.
fn load_uniform(args: &IdentifyArgs, input: &InputCsv) -> Result<dataset::Dataset, CliError> {
    match input.dataset() {
        Err(e @ ident::Error::NonUniformSampling { .. }) => Err(CliError::Message(format!(
            "{}: {e}: a frequency response needs uniform sampling; for uneven time stamps \
             (dropped frames) fit the grey-box strip in time: --model greybox without --frf",
            args.input.display()
        ))),
        other => Ok(other?),
    }
}

fn welch_options(args: &IdentifyArgs) -> Result<WelchOptions, ident::Error> {
    WelchOptions::builder().segment_len(args.segment).build()
}

/// `--frf`: the empirical response with the models' over its grid, as a table or one JSON
/// object (`fit`: the fit's own summary), and the Bode figure with --plot.
fn frf_report(
    args: &IdentifyArgs,
    data: &dataset::Dataset,
    models: &[(String, TransferFunction)],
    fit: serde_json::Value,
) -> Result<(), CliError> {
    let frf = welch_frf(data, &welch_options(args)?)?;
    eprintln!(
        "ipmc identify: frequency response from {} segments of {} samples (Hann, 50 % overlap), {} frequencies",
        frf.n_averages,
        frf.segment_len,
        frf.len()
    );
    let mut responses = Vec::with_capacity(models.len());
    for (label, tf) in models {
        responses.push((label.as_str(), tf.freq_response(&frf.frequency_hz)?));
    }
    if let Some(stem) = &args.plot {
        let refs: Vec<(&str, &[ipmc::plant::Complex64])> =
            responses.iter().map(|(l, h)| (*l, h.as_slice())).collect();
        let fig =
            ipmc_paper::figure::bode_figure(format!("Bode: {}", args.input.display()), &frf, &refs);
        crate::files::write_figure(&fig, stem)?;
        eprintln!(
            "ipmc identify: wrote {} and {}",
            stem.with_extension("png").display(),
            stem.with_extension("svg").display()
        );
    }
    let bodes: Vec<(&str, Vec<f64>, Vec<f64>)> = responses
        .iter()
        .map(|(l, h)| {
            let (m, p) = ident::frf::bode(h);
            (*l, m, p)
        })
        .collect();
    if args.json {
        let models_json: Vec<serde_json::Value> = bodes
            .iter()
            .map(|(l, m, p)| serde_json::json!({"label": l, "magnitude": m, "phase_deg": p}))
            .collect();
        let std: Vec<serde_json::Value> = frf
            .magnitude_std
            .iter()
            .map(|&v| finite_or_null(v))
            .collect();
        println!(
            "{}",
            serde_json::json!({
                "ts_s": frf.ts_s,
                "segment_len": frf.segment_len,
                "n_averages": frf.n_averages,
                "frequency_hz": frf.frequency_hz,
                "magnitude": frf.magnitude,
                "phase_deg": frf.phase_deg,
                "coherence": frf.coherence,
                "magnitude_std": std,
                "models": models_json,
                "fit": fit,
            })
        );
        return Ok(());
    }
    let mut header = format!(
        "{:>12} {:>13} {:>11} {:>9}",
        "f (Hz)", "|H|", "phase (deg)", "γ²"
    );
    for (l, _, _) in &bodes {
        header.push_str(&format!("  {:>13} {:>11}", format!("{l} |H|"), "phase"));
    }
    println!("{header}");
    for k in 0..frf.len() {
        let mut line = format!(
            "{:>12.6} {:>13.6e} {:>11.2} {:>9.4}",
            frf.frequency_hz[k], frf.magnitude[k], frf.phase_deg[k], frf.coherence[k]
        );
        for (_, m, p) in &bodes {
            line.push_str(&format!("  {:>13.6e} {:>11.2}", m[k], p[k]));
        }
        println!("{line}");
    }
    Ok(())
}

/// `--fit-domain frequency`: the transfer function fitted to the empirical response.
fn run_frequency_fit(
    args: &IdentifyArgs,
    data: &dataset::Dataset,
    spec: &ModelOrders,
) -> Result<(), CliError> {
    let started = std::time::Instant::now();
    let frf = welch_frf(data, &welch_options(args)?)?;
    let fit = fit_frf(&frf, spec, &FrfFitOptions::default())?;
    let seconds = started.elapsed().as_secs_f64();
    // The same yardstick as the time-domain fit: the simulation's fit % on the recording.
    let yhat = fit.tf.forced_response(data.u())?;
    let time_fit = ident::metrics::fit_percent(data.y(), &yhat)?;
    let summary = serde_json::json!({
        "domain": "frequency",
        "ts_s": data.ts_s(),
        "num": fit.tf.num(),
        "den": fit.tf.den(),
        "fit_percent": finite_or_null(time_fit),
        "frequency_fit_percent": finite_or_null(fit.fit_percent),
        "weighted_error": finite_or_null(fit.weighted_error),
        "chi2_per_frequency": finite_or_null(fit.chi2_per_frequency),
        "frequencies": fit.frequency_hz.len(),
        "sk_iterations": fit.sk_iterations,
        "gauss_newton_steps": fit.gauss_newton_steps,
        "stable": fit.stable,
        "seconds": seconds,
    });
    if args.frf {
        let label = format!("order-{} fit (frequency)", args.order);
        return frf_report(args, data, &[(label, fit.tf.clone())], summary);
    }
    if args.json {
        println!("{summary}");
        return Ok(());
    }
    println!(
        "Order-{} model fitted to the frequency response (ts = {} s, {} frequencies, {} averages):",
        args.order,
        data.ts_s(),
        fit.frequency_hz.len(),
        frf.n_averages
    );
    println!("  num = {:?}", fit.tf.num());
    println!("  den = {:?}", fit.tf.den());
    println!(
        "  weighted error {:.6e} ({:.3} per frequency, ≈ 1 within the estimate's scatter), frequency fit {:.3} %",
        fit.weighted_error, fit.chi2_per_frequency, fit.fit_percent
    );
    println!(
        "  simulation fit on the recording {time_fit:.3} %; {} Sanathanan-Koerner iterations, {} Gauss-Newton steps{}; {:.1} ms",
        fit.sk_iterations,
        fit.gauss_newton_steps,
        if fit.stable { "" } else { "; UNSTABLE poles" },
        seconds * 1e3
    );
    Ok(())
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
enum IdentModel {
    /// A discrete transfer function (the paper's black box).
    Tf,
    /// The grey-box strip (K, τ1, β, τr) with intervals.
    Greybox,
    /// A continuous-time transfer function (--poles, --zeros, a delay) with intervals, at the
    /// recording's own time stamps.
    Ct,
}

/// The flags of `--model ct`.
#[derive(Debug, clap::Args)]
pub(crate) struct CtArgs {
    /// With --model ct: the number of poles (1 ..= 8).
    #[arg(long)]
    poles: Option<usize>,
    /// With --model ct: the number of zeros (< --poles).
    #[arg(long)]
    zeros: Option<usize>,
    /// With --model ct or greybox: fit an input delay (dead time, ≥ 0 s).
    #[arg(long, conflicts_with = "delay_s")]
    fit_delay: bool,
    /// With --model ct: a known input delay in seconds.
    #[arg(long)]
    delay_s: Option<f64>,
}

pub(crate) fn run(args: &IdentifyArgs) -> Result<(), CliError> {
    let input = InputCsv::read(args)?;
    if let Some(stem) = &args.plot {
        check_out_path("--plot", &stem.with_extension("png"))?;
        check_out_path("--plot", &stem.with_extension("svg"))?;
    }
    let frequency = args.fit_domain == FitDomain::Frequency;
    match args.model {
        IdentModel::Ct => {
            refuse_greybox_flags(args, true)?;
            if args.frf || frequency {
                return Err(CliError::Message(
                    "--frf and --fit-domain frequency go with --model tf (or --frf with \
                     --model greybox), not --model ct"
                        .into(),
                ));
            }
            run_ct(args, &input)
        }
        IdentModel::Greybox => {
            refuse_ct_flags(&args.ct, true)?;
            if frequency {
                return Err(CliError::Message(
                    "--fit-domain frequency fits a transfer function: use --model tf (the \
                     grey-box strip is fitted in time, at the recording's own time stamps)"
                        .into(),
                ));
            }
            if args.frf {
                return run_greybox_frf(args, &input);
            }
            run_identify_greybox(args, &input)
        }
        IdentModel::Tf => {
            refuse_ct_flags(&args.ct, false)?;
            refuse_greybox_flags(args, false)?;
            run_tf(args, &input)
        }
    }
}

/// `--model tf`: the discrete transfer function, in time (output error) or frequency.
fn run_tf(args: &IdentifyArgs, input: &InputCsv) -> Result<(), CliError> {
    let frequency = args.fit_domain == FitDomain::Frequency;
    let mut data = if args.frf || frequency {
        load_uniform(args, input)?
    } else {
        input.dataset()?
    };
    if args.remove_offset {
        data = data.remove_offset().0;
    }
    // `new` names a bad --order as such; then the delay.
    ModelOrders::new(args.order)?;
    let spec = ModelOrders::with_orders(args.order, args.order, args.delay)?;
    if frequency {
        return run_frequency_fit(args, &data, &spec);
    }
    eprintln!(
        "ipmc identify: {} samples at ts = {} s, order {}",
        data.len(),
        data.ts_s(),
        args.order
    );
    let started = std::time::Instant::now();
    let fit = oe::output_error(&data, &spec, &oe::OeOptions::default())?;
    let seconds = started.elapsed().as_secs_f64();
    let reduced = match args.reduce {
        None => None,
        Some(order) => Some(reduce_tf(args, &data, &fit.tf, order)?),
    };
    if args.frf {
        let mut models = vec![(format!("order-{} fit", args.order), fit.tf.clone())];
        if let Some((r, _)) = &reduced {
            models.push((format!("reduced to {}", r.model.order()), r.model.clone()));
        }
        let summary = json::merged(&[
            json::pick(&json::to_value(&fit)?, &["fit_percent"]),
            serde_json::json!({
                "domain": "time",
                "num": fit.tf.num(),
                "den": fit.tf.den(),
                "seconds": seconds,
            }),
        ]);
        return frf_report(args, &data, &models, summary);
    }
    if args.json {
        println!("{}", tf_json(args, &data, &fit, reduced.as_ref(), seconds)?);
        return Ok(());
    }
    print_tf(args, &data, &fit, seconds)?;
    if let Some((r, fit_percent)) = reduced {
        println!(
            "Reduced to order {} ({:?}):",
            r.model.order(),
            args.reduce_method
        );
        println!("  num = {:?}", r.model.num());
        println!("  den = {:?}", r.model.den());
        println!(
            "  fit {fit_percent:.3} %, Hankel singular values {:?}",
            r.hankel_singular_values
        );
    }
    Ok(())
}

/// `--reduce`: the fitted model reduced to `order`, with its simulation's fit %.
fn reduce_tf(
    args: &IdentifyArgs,
    data: &dataset::Dataset,
    tf: &TransferFunction,
    order: usize,
) -> Result<(reduce::Reduction, f64), CliError> {
    let r = match args.reduce_method {
        ReduceMethod::Modal => ident::modal::modal_reduction(tf, order)?,
        ReduceMethod::Residualize => reduce::balanced_residualization(tf, order)?,
        ReduceMethod::Truncate => reduce::balanced_truncation(tf, order)?,
        ReduceMethod::Cancel => reduce::cancel_and_reduce(tf, order, 1e-4)?,
    };
    let yhat = r.model.forced_response(data.u())?;
    let fit_percent = ident::metrics::fit_percent(data.y(), &yhat)?;
    Ok((r, fit_percent))
}

/// `--model tf --json`: the fit's summary ([`oe::OeFit`]'s `start`, `fit_percent`, `mse`,
/// `termination`), its polynomials, and the reduction's.
fn tf_json(
    args: &IdentifyArgs,
    data: &dataset::Dataset,
    fit: &oe::OeFit,
    reduced: Option<&(reduce::Reduction, f64)>,
    seconds: f64,
) -> Result<serde_json::Value, CliError> {
    let reduced_json = match reduced {
        None => serde_json::Value::Null,
        Some((r, fit_percent)) => json::merged(&[
            json::pick(&json::to_value(r)?, &["hankel_singular_values"]),
            serde_json::json!({
                "num": r.model.num(),
                "den": r.model.den(),
                "fit_percent": fit_percent,
                "method": format!("{:?}", args.reduce_method).to_lowercase(),
            }),
        ]),
    };
    Ok(json::merged(&[
        json::pick(
            &json::to_value(fit)?,
            &["start", "fit_percent", "mse", "termination"],
        ),
        serde_json::json!({
            "ts_s": data.ts_s(),
            "num": fit.tf.num(),
            "den": fit.tf.den(),
            "seconds": seconds,
            "reduced": reduced_json,
        }),
    ]))
}

/// `--model tf`: the fit for people, with its residual checks.
fn print_tf(
    args: &IdentifyArgs,
    data: &dataset::Dataset,
    fit: &oe::OeFit,
    seconds: f64,
) -> Result<(), CliError> {
    println!(
        "Identified order-{} model (ts = {} s):",
        args.order,
        data.ts_s()
    );
    println!("  num = {:?}", fit.tf.num());
    println!("  den = {:?}", fit.tf.den());
    let start = match fit.start {
        oe::OeStart::Arx => "ARX start",
        _ => "continuous-time start (a step: no ARX)",
    };
    println!(
        "  fit {:.3} %  ({start} {:.3} %, Steiglitz-McBride {:.3} %), MSE {:.6e}",
        fit.fit_percent, fit.arx_fit_percent, fit.sm_fit_percent, fit.mse
    );
    println!(
        "  {} Levenberg-Marquardt iterations, stopped: {}; {:.1} ms",
        fit.lm_iterations,
        fit.termination,
        seconds * 1e3
    );
    match fit.tf.dc_gain() {
        Some(g) => println!("  DC gain {g:.6}"),
        None => println!("  DC gain unbounded (a pole at z = 1)"),
    }
    // Residual checks at 99 %: white residuals and no input left in them mean the structure
    // captured the dynamics; failures point at noise colour or a missing mode.
    let yhat = fit.tf.forced_response(data.u())?;
    let residuals: Vec<f64> = data.y().iter().zip(&yhat).map(|(a, b)| a - b).collect();
    let max_lag = 25.min(data.len() / 4);
    let white = ident::metrics::residual_whiteness(&residuals, max_lag)?;
    let cross = ident::metrics::input_residual_correlation(data.u(), &residuals, max_lag)?;
    let verdict = |passed: bool| if passed { "pass" } else { "fail" };
    println!(
        "  residual whiteness (lags 1..{max_lag}, 99 %): {} (worst {:.3} at lag {}, bound {:.3})",
        verdict(white.passed),
        white.worst_value,
        white.worst_lag,
        white.bound
    );
    println!(
        "  input-residual correlation (lags ±{max_lag}, 99 %): {} (worst {:.3} at lag {})",
        verdict(cross.passed),
        cross.worst_value,
        cross.worst_lag
    );
    Ok(())
}

/// A fitted parameter as printed: its JSON key, its label for people, its estimate.
struct Row {
    key: String,
    label: String,
    estimate: ident::Estimate,
}

impl Row {
    fn new(key: impl Into<String>, label: impl Into<String>, estimate: ident::Estimate) -> Self {
        Self {
            key: key.into(),
            label: label.into(),
            estimate,
        }
    }
}

/// The delay, offset and drift, those fitted.
fn nuisance_rows(n: &ident::Nuisance) -> impl Iterator<Item = Row> {
    [
        ("delay_s", "delay (s)", n.delay_s),
        ("offset", "offset", n.offset),
        ("drift_per_s", "drift (per s)", n.drift_per_s),
    ]
    .into_iter()
    .filter_map(|(key, label, e)| e.map(|e| Row::new(key, label, e)))
}

/// `parameters`: each row's [`ident::Estimate`] (`value`, `std_err`, `ci95`) by its key.
fn parameters_json(rows: &[Row]) -> Result<serde_json::Value, CliError> {
    let mut params = serde_json::Map::new();
    for row in rows {
        params.insert(row.key.clone(), json::to_value(&row.estimate)?);
    }
    Ok(serde_json::Value::Object(params))
}

/// The fit's [`ident::FitQuality`] as the JSON has it: its fields, the covariance by name,
/// the Jacobian's condition only `with_condition`.
fn quality_json(
    q: &ident::FitQuality,
    with_condition: bool,
) -> Result<serde_json::Value, CliError> {
    let mut keys = vec![
        "fit_percent",
        "residual_std",
        "residual_lag1",
        "iterations",
        "termination",
    ];
    if with_condition {
        keys.push("condition");
    }
    Ok(json::merged(&[
        json::pick(&json::to_value(q)?, &keys),
        serde_json::json!({"covariance": covariance_name(q.covariance)}),
    ]))
}

/// The rows for people, each with its 95 % interval.
fn print_rows(rows: &[Row]) {
    for row in rows {
        let e = &row.estimate;
        println!(
            "  {:<18} {:>12.6e}   [{:.6e}, {:.6e}]",
            row.label, e.value, e.ci95[0], e.ci95[1]
        );
    }
}

/// `--model greybox --frf`: the strip fitted at the (uniform) time stamps, its ZOH response
/// over the empirical one.
fn run_greybox_frf(args: &IdentifyArgs, input: &InputCsv) -> Result<(), CliError> {
    let data = load_uniform(args, input)?;
    let rec = dataset::Recording::from_dataset(&data);
    let fit = ident::greybox::fit_greybox(&rec, &greybox_options(args)?)?;
    // (A fitted delay is not in the overlay: the strip's own response.)
    let tf = fit.model.discretize(data.ts_s())?;
    let summary = serde_json::json!({
        "model": "greybox",
        "gain": fit.gain.value,
        "tau1_s": fit.tau1_s.value,
        "beta": fit.beta.value,
        "tau_r_s": fit.tau_r_s.value,
        "fit_percent": fit.quality.fit_percent,
    });
    frf_report(args, &data, &[("grey-box strip".to_string(), tf)], summary)
}

/// The grey-box fit the flags ask for.
fn greybox_options(args: &IdentifyArgs) -> Result<ident::greybox::GreyBoxOptions, CliError> {
    if args.max_delay_s.is_some() && !args.ct.fit_delay {
        return Err(CliError::Message("--max-delay-s needs --fit-delay".into()));
    }
    let fit = ident::FitOptions::builder()
        .drift(args.drift)
        .delay(if args.ct.fit_delay {
            ident::Delay::Fit
        } else {
            ident::Delay::None
        })
        .covariance(match args.covariance {
            CovarianceFlag::Auto => ident::uncertainty::CovarianceMethod::Auto,
            CovarianceFlag::White => ident::uncertainty::CovarianceMethod::White,
            CovarianceFlag::NeweyWest => {
                ident::uncertainty::CovarianceMethod::NeweyWest { lags: None }
            }
        })
        .build()?;
    Ok(ident::greybox::GreyBoxOptions::builder()
        .fit(fit)
        .resonance(args.resonance)
        .max_delay_s(args.max_delay_s)
        .quantum(args.quantum)
        .build()?)
}

fn run_identify_greybox(args: &IdentifyArgs, input: &InputCsv) -> Result<(), CliError> {
    let rec = input.recording()?;
    let t = rec.t_s();
    eprintln!(
        "ipmc identify: {} samples over {} s (steps {}–{} s), grey-box strip",
        rec.len(),
        Num(t[t.len() - 1] - t[0]),
        Num(t
            .windows(2)
            .map(|w| w[1] - w[0])
            .fold(f64::INFINITY, f64::min)),
        Num(t.windows(2).map(|w| w[1] - w[0]).fold(0.0, f64::max)),
    );
    let options = greybox_options(args)?;
    let started = std::time::Instant::now();
    let fit = ident::greybox::fit_greybox(&rec, &options)?;
    let seconds = started.elapsed().as_secs_f64();
    let mut rows = vec![
        Row::new("gain", "K (output per V)", fit.gain),
        Row::new("tau1_s", "τ1 (s)", fit.tau1_s),
        Row::new("beta", "β", fit.beta),
        Row::new("tau_r_s", "τr (s)", fit.tau_r_s),
        Row::new("static_gain", "K(1 − β)", fit.static_gain),
    ];
    if let Some(f) = fit.resonance_hz {
        rows.push(Row::new("resonance_hz", "resonance (Hz)", f));
    }
    if let Some(z) = fit.damping {
        rows.push(Row::new("damping", "damping ζ", z));
    }
    rows.extend(nuisance_rows(&fit.nuisance));
    if args.json {
        let out = json::merged(&[
            quality_json(&fit.quality, false)?,
            serde_json::json!({
                "model": "greybox",
                "samples": rec.len(),
                "parameters": parameters_json(&rows)?,
                "quantum": args.quantum,
                "reading_noise_std": fit.reading_noise_std,
                "seconds": seconds,
            }),
        ]);
        println!("{out}");
        return Ok(());
    }
    println!(
        "Grey-box strip K (τr s + 1 − β) / ((τ1 s + 1)(τr s + 1)){}{}, 95 % intervals:",
        if args.resonance {
            " · ωn²/(s² + 2ζωn s + ωn²)"
        } else {
            ""
        },
        if args.ct.fit_delay {
            " · e^(−s delay)"
        } else {
            ""
        }
    );
    print_rows(&rows);
    println!(
        "  fit {:.3} %, residual σ {:.3e}, lag-1 autocorrelation {:.3}; intervals: {}; {} iterations ({:?}), {:.1} ms",
        fit.quality.fit_percent,
        fit.quality.residual_std,
        fit.quality.residual_lag1,
        covariance_name(fit.quality.covariance),
        fit.quality.iterations,
        fit.quality.termination,
        seconds * 1e3
    );
    if let Some(sigma) = fit.reading_noise_std {
        println!("  the readings' noise before the pixels: σ {sigma:.3e}");
    }
    if !(0.0..=1.0).contains(&fit.beta.value) {
        println!(
            "  β is outside [0, 1] by the noise; the model uses β = {}",
            Num(fit.model.beta())
        );
    }
    Ok(())
}

/// The ct flags belong to `--model ct` (`--fit-delay` to the grey box too).
fn refuse_ct_flags(ct: &CtArgs, greybox: bool) -> Result<(), CliError> {
    let given = [
        (ct.poles.is_some(), "--poles"),
        (ct.zeros.is_some(), "--zeros"),
        (ct.fit_delay && !greybox, "--fit-delay"),
        (ct.delay_s.is_some(), "--delay-s"),
    ];
    match given.iter().find(|(on, _)| *on) {
        Some((_, flag)) => Err(CliError::Message(format!(
            "{flag} is a continuous-time option: add --model ct{}",
            if *flag == "--fit-delay" {
                " (or --model greybox)"
            } else {
                ""
            }
        ))),
        None => Ok(()),
    }
}

/// The grey-box flags belong to `--model greybox` (`--drift` to ct too).
fn refuse_greybox_flags(args: &IdentifyArgs, ct: bool) -> Result<(), CliError> {
    let given = [
        (args.drift && !ct, "--drift"),
        (args.resonance, "--resonance"),
        (args.max_delay_s.is_some(), "--max-delay-s"),
        (args.quantum.is_some(), "--quantum"),
        (args.covariance != CovarianceFlag::Auto, "--covariance"),
    ];
    match given.iter().find(|(on, _)| *on) {
        Some((_, flag)) => Err(CliError::Message(format!(
            "{flag} is a grey-box option: add --model greybox{}",
            if *flag == "--drift" {
                " (or --model ct)"
            } else {
                ""
            }
        ))),
        None => Ok(()),
    }
}

/// `--model ct`: the continuous-time transfer function with intervals.
fn run_ct(args: &IdentifyArgs, input: &InputCsv) -> Result<(), CliError> {
    let options = ct_options(args)?;
    let rec = input.recording()?;
    let t = rec.t_s();
    eprintln!(
        "ipmc identify: {} samples over {} s, continuous-time model with {} poles, {} zeros",
        rec.len(),
        Num(t[t.len() - 1] - t[0]),
        options.n_poles(),
        options.n_zeros()
    );
    let started = std::time::Instant::now();
    let fit = ident::ct::fit_ct(&rec, &options)?;
    let seconds = started.elapsed().as_secs_f64();
    let rows = ct_rows(&fit);
    let fixed_delay = match options.fit().delay() {
        ident::Delay::Fixed { delay_s } => Some(delay_s),
        _ => None,
    };
    let tf = fit.model.to_continuous_tf()?;
    if args.json {
        let out = json::merged(&[
            quality_json(&fit.quality, true)?,
            serde_json::json!({
                "model": "ct",
                "samples": rec.len(),
                "poles": options.n_poles(),
                "zeros": options.n_zeros(),
                "parameters": parameters_json(&rows)?,
                "fixed_delay_s": fixed_delay,
                "num": tf.num(),
                "den": tf.den(),
                "dc_gain": fit.dc_gain().value,
                "seconds": seconds,
            }),
        ]);
        println!("{out}");
        return Ok(());
    }
    println!(
        "Continuous-time model K Π(τz s + 1) / Π(poles), {} poles, {} zeros, 95 % intervals:",
        options.n_poles(),
        options.n_zeros()
    );
    print_rows(&rows);
    if let Some(d) = fixed_delay {
        println!("  delay (s, fixed)   {d}");
    }
    println!("  num(s) = {:?}", tf.num());
    println!("  den(s) = {:?}", tf.den());
    println!(
        "  fit {:.3} %, residual σ {:.3e}, lag-1 autocorrelation {:.3}{}; Jacobian condition {:.1e}; {} iterations ({:?}), {:.1} ms",
        fit.quality.fit_percent,
        fit.quality.residual_std,
        fit.quality.residual_lag1,
        if fit.quality.residual_lag1.abs() > 0.2 {
            " (coloured: the intervals are too narrow)"
        } else {
            ""
        },
        fit.quality.condition,
        fit.quality.iterations,
        fit.quality.termination,
        seconds * 1e3
    );
    Ok(())
}

/// The continuous-time fit the flags ask for.
fn ct_options(args: &IdentifyArgs) -> Result<ident::ct::CtOptions, CliError> {
    use ident::ct::Delay;
    let n_poles = args.ct.poles.ok_or_else(|| {
        CliError::Message("--model ct needs --poles N (and optionally --zeros M < N)".into())
    })?;
    if args.reduce.is_some() {
        return Err(CliError::Message("--reduce is a --model tf option".into()));
    }
    let delay = match (args.ct.fit_delay, args.ct.delay_s) {
        (true, _) => Delay::Fit,
        (false, Some(delay_s)) => Delay::Fixed { delay_s },
        (false, None) => Delay::None,
    };
    let fit = ident::FitOptions::builder()
        .delay(delay)
        .drift(args.drift)
        .build()?;
    Ok(
        ident::ct::CtOptions::builder(n_poles, args.ct.zeros.unwrap_or(0))
            .fit(fit)
            .build()?,
    )
}

/// The continuous-time fit's parameters: K, the poles, the zeros, the nuisance ones.
fn ct_rows(fit: &ident::ct::CtFit) -> Vec<Row> {
    use ident::ct::PoleEstimate;
    let mut rows = vec![Row::new("gain", "K = DC gain", fit.gain)];
    let (mut real, mut pair) = (0, 0);
    for p in &fit.poles {
        match p {
            PoleEstimate::Real { tau_s } => {
                rows.push(Row::new(
                    format!("tau_s[{real}]"),
                    format!("τ{real} (s)"),
                    *tau_s,
                ));
                real += 1;
            }
            PoleEstimate::Pair { wn_rad_s, zeta } => {
                rows.push(Row::new(
                    format!("wn_rad_s[{pair}]"),
                    format!("ωn{pair} (rad/s)"),
                    *wn_rad_s,
                ));
                rows.push(Row::new(format!("zeta[{pair}]"), format!("ζ{pair}"), *zeta));
                pair += 1;
            }
        }
    }
    for (i, z) in fit.zeros_tau_s.iter().enumerate() {
        rows.push(Row::new(
            format!("zero_tau_s[{i}]"),
            format!("τz{i} (s)"),
            *z,
        ));
    }
    rows.extend(nuisance_rows(&fit.nuisance));
    rows
}

#[derive(Debug, Clone, Copy, ValueEnum)]
enum ReduceMethod {
    /// Keep the modes of lowest natural frequency and match the DC gain: the paper's
    /// reduction for the band below 1 Hz (drops the bending resonance).
    Modal,
    /// Balanced residualization: keeps the DC gain exactly (the paper's "adjustment of
    /// residual terms").
    Residualize,
    /// Square-root balanced truncation (SLICOT AB09AD's method): keeps the high-frequency
    /// behaviour.
    Truncate,
    /// Cancel pole-zero pairs closer than 1e-4 first, then residualize.
    Cancel,
}

/// The most bytes `--input` may hold (1 GiB, some 25 million rows of `t_s,u,y`): a wrong
/// file or an endless pipe is an error, not an exhausted memory.
const MAX_INPUT_BYTES: u64 = 1 << 30;

/// `--input`, read once front to back (a FIFO or `<(…)` can be read only once), and the
/// columns to take from it.
struct InputCsv {
    path: PathBuf,
    bytes: Vec<u8>,
    columns: dataset::Columns,
}

impl InputCsv {
    fn read(args: &IdentifyArgs) -> Result<Self, CliError> {
        use std::io::Read;
        let path = args.input.display();
        let file =
            std::fs::File::open(&args.input).map_err(|e| CliError::io(path.to_string(), e))?;
        let mut bytes = Vec::new();
        file.take(MAX_INPUT_BYTES + 1)
            .read_to_end(&mut bytes)
            .map_err(|e| CliError::io(path.to_string(), e))?;
        if bytes.len() as u64 > MAX_INPUT_BYTES {
            return Err(CliError::Message(format!(
                "{path}: more than {} MiB: not a recording this command reads",
                MAX_INPUT_BYTES >> 20
            )));
        }
        let columns = dataset::Columns::builder()
            .time(args.time_column.as_str())
            .input(input_column(&args.input_column, &bytes))
            .output(args.output_column.as_str())
            .build()?;
        Ok(Self {
            path: args.input.clone(),
            bytes,
            columns,
        })
    }

    /// The recording as a uniformly sampled dataset.
    fn dataset(&self) -> Result<dataset::Dataset, ident::Error> {
        dataset::Dataset::from_csv_reader(self.bytes.as_slice(), &self.columns)
            .map_err(|e| self.named(e))
    }

    /// The recording at its own time stamps.
    fn recording(&self) -> Result<dataset::Recording, ident::Error> {
        dataset::Recording::from_csv_reader(self.bytes.as_slice(), &self.columns)
            .map_err(|e| self.named(e))
    }

    /// A read error names the file, not the in-memory reader.
    fn named(&self, e: ident::Error) -> ident::Error {
        match e {
            ident::Error::Io { source, .. } => ident::Error::Io {
                path: self.path.clone(),
                source,
            },
            other => other,
        }
    }
}

/// The input column: `--input-column`, except that the default `u` falls back to `u_v` (what
/// `ipmc plant` writes) when the file's header has no `u`.
fn input_column(flag: &str, csv: &[u8]) -> String {
    if flag != "u" {
        return flag.to_owned();
    }
    // A header longer than 64 KiB is not ours to guess at.
    let head = &csv[..csv.len().min(1 << 16)];
    let line = head.split(|&b| b == b'\n').next().unwrap_or_default();
    let names: Vec<String> = String::from_utf8_lossy(line)
        .trim_end()
        .split(',')
        .map(|n| n.trim().trim_matches('"').to_string())
        .collect();
    if !names.iter().any(|n| n == "u") && names.iter().any(|n| n == "u_v") {
        eprintln!("ipmc identify: no column `u`, reading the drive from `u_v`");
        return "u_v".into();
    }
    flag.to_owned()
}

/// `--covariance`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
enum CovarianceFlag {
    /// The white formula unless the residuals are coloured, then Newey–West.
    Auto,
    /// σ²(JᵀJ)⁻¹ always.
    White,
    /// Newey–West with the bandwidth from the residuals.
    NeweyWest,
}

/// How the intervals were computed, for people and JSON.
fn covariance_name(used: ident::uncertainty::CovarianceUsed) -> String {
    match used {
        ident::uncertainty::CovarianceUsed::NeweyWest { lags } => {
            format!("newey-west ({lags} lags: coloured residuals)")
        }
        _ => "white".into(),
    }
}
