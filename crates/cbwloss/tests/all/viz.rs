//! Pictures a person reads: the charts' data (axes, ticks, series, legends) for fixed inputs,
//! drawn PNGs that hold text, and labelled composites.

use cbwloss::viz::{
    clipped_range, composite, format_tick, format_value, learning_curve_figure, loss_figure,
    moving_average, plot_size, quietest_corner, trajectory_figure, Axis, ChartSpec, ColourBar,
    LearningCurveData, LegendAt, LossCurveData, Marker, Panel, Picture, Series, Stroke, LINE_PX,
    MIN_PANEL_WIDTH,
};

fn distinct_colours(p: &Picture) -> usize {
    let mut set = std::collections::HashSet::new();
    for c in p.rgb.chunks(3) {
        set.insert((c[0], c[1], c[2]));
    }
    set.len()
}

/// Pixels dark enough to be text or axes (every channel below 60).
fn dark_pixels(p: &Picture) -> usize {
    p.rgb
        .chunks(3)
        .filter(|c| c.iter().all(|v| *v < 60))
        .count()
}

fn small_loss_data() -> LossCurveData {
    LossCurveData {
        run: "tiny-run".into(),
        train: vec![(0, 1.0), (1, 0.8), (2, 0.6), (3, 0.5)],
        val: vec![(3, 0.7)],
        val_depth: vec![(3, 0.3, 0.6)],
        terms: Vec::new(),
        learning_rate: vec![(0, 1e-4), (3, 1e-4)],
    }
}

#[test]
fn ticks_are_round_numbers_with_the_decimals_their_step_needs() {
    let a = Axis::new("x", 0.0, 1.0, 6, false);
    assert_eq!(a.tick_step, 0.2);
    assert_eq!(a.tick_labels(), ["0.0", "0.2", "0.4", "0.6", "0.8", "1.0"]);
    // Steps: ticks 1 apart at least.
    let s = Axis::new("step", 0.0, 3.0, 12, true);
    assert_eq!(s.ticks, [0.0, 1.0, 2.0, 3.0]);
    // Never fewer than two numbers on an axis.
    let narrow = Axis::new("y", 0.331, 0.389, 3, false);
    assert!(narrow.ticks.len() >= 2, "{narrow:?}");
    // An empty range is widened around its value.
    let flat = Axis::new("y", 2.0, 2.0, 5, false);
    assert!(
        flat.lo < 2.0 && flat.hi > 2.0 && flat.ticks.contains(&2.0),
        "{flat:?}"
    );
    assert_eq!(format_tick(0.05, 0.05), "0.05");
    assert_eq!(format_tick(100.0, 50.0), "100");
    assert_eq!(format_tick(-0.0, 0.5), "0.0");
    assert_eq!(format_tick(2e-4, 1e-4), "2e-4");
    assert_eq!(format_tick(1.5e-4, 5e-5), "1.5e-4");
    assert_eq!(format_value(0.70412), "0.704");
    assert_eq!(format_value(1.0), "1");
    assert_eq!(format_value(6.5712), "6.57");
}

#[test]
fn loss_figure_data_for_a_small_run() {
    let fig = loss_figure(&small_loss_data());
    assert_eq!(fig.title, "tiny-run: training");
    assert_eq!(fig.width, 800);
    // Loss; validation AbsRel | δ<1.25; learning rate.
    let shape: Vec<usize> = fig.rows.iter().map(|r| r.charts.len()).collect();
    assert_eq!(shape, [1, 2, 1]);
    let loss = &fig.rows[0].charts[0];
    assert_eq!(loss.title, "loss");
    assert_eq!(loss.x.label, "step");
    assert_eq!(loss.x.ticks, [0.0, 1.0, 2.0, 3.0]);
    assert_eq!((loss.x.lo, loss.x.hi), (0.0, 3.0));
    // From the smallest to the largest value (fewer than 50: no clipping), 5 % either side.
    assert!((loss.y.lo - 0.475).abs() < 1e-12 && (loss.y.hi - 1.025).abs() < 1e-12);
    assert_eq!(loss.y.tick_labels(), ["0.6", "0.8", "1.0"]);
    let labels: Vec<&str> = loss
        .series
        .iter()
        .filter_map(|s| s.label.as_deref())
        .collect();
    assert_eq!(
        labels,
        ["train, each step", "train, mean of 20 steps", "validation"]
    );
    assert_eq!(
        loss.series[1].points,
        moving_average(&small_loss_data().train, 20)
    );
    for (got, want) in loss.series[1].points.iter().zip([1.0, 0.9, 0.8, 0.725]) {
        assert!((got.1 - want).abs() < 1e-6, "{got:?} vs {want}");
    }
    assert_eq!(loss.series[2].points, [(3.0, 0.699999988079071)]);
    assert_eq!(loss.series[2].stroke, Stroke::LineMarkers(Marker::Circle));
    let (abs_rel, a1) = (&fig.rows[1].charts[0], &fig.rows[1].charts[1]);
    assert!(abs_rel.title.contains("AbsRel") && a1.title.contains("δ<1.25"));
    assert_eq!(abs_rel.series[0].points, [(3.0, 0.3)]);
    assert_eq!(a1.series[0].points, [(3.0, 0.6)]);
    let lr = &fig.rows[2].charts[0];
    assert!(lr.title.contains("learning rate"));
    assert!(lr.y.ticks.contains(&1e-4), "{:?}", lr.y);
    let lr_labels = lr.y.tick_labels();
    assert!(
        lr_labels.iter().any(|l| l == "1.0e-4" || l == "1e-4"),
        "{lr_labels:?}"
    );
    // Without depth metrics or a schedule: the loss alone.
    let bare = loss_figure(&LossCurveData {
        val_depth: Vec::new(),
        learning_rate: Vec::new(),
        ..small_loss_data()
    });
    assert_eq!(bare.rows.len(), 1);
    // Loss terms on demand: a panel of their own under the loss, one line per term.
    let terms = loss_figure(&LossCurveData {
        terms: vec![
            ("photo_tgt".into(), vec![(0, 0.2), (3, 0.1)]),
            ("dsc_tgt".into(), vec![(0, 0.05), (3, 0.04)]),
        ],
        ..small_loss_data()
    });
    let panel = &terms.rows[1].charts[0];
    assert!(panel.title.starts_with("loss terms"), "{}", panel.title);
    let names: Vec<&str> = panel
        .series
        .iter()
        .filter_map(|s| s.label.as_deref())
        .collect();
    assert_eq!(names, ["photo_tgt", "dsc_tgt"]);
    assert_ne!(panel.series[0].colour, panel.series[1].colour);
}

#[test]
fn the_loss_chart_clips_rare_spikes_at_the_98th_percentile() {
    let mut v: Vec<f64> = (0..100).map(|i| 1.0 - i as f64 / 200.0).collect();
    v[3] = 50.0; // a spike
    let (lo, hi, above) = clipped_range(v.iter().copied()).expect("values");
    assert_eq!(lo, 0.505);
    assert!(hi < 1.0 && above == 2, "{hi} {above}");
    // Below 50 values: the whole range.
    let (_, hi, above) = clipped_range(v[..40].iter().copied()).expect("values");
    assert_eq!((hi, above), (50.0, 0));
    let train: Vec<(usize, f32)> = v.iter().enumerate().map(|(i, x)| (i, *x as f32)).collect();
    let fig = loss_figure(&LossCurveData {
        run: "r".into(),
        train,
        ..Default::default()
    });
    let loss = &fig.rows[0].charts[0];
    assert!(loss.y.hi < 2.0, "{:?}", loss.y);
    // Long runs: each series drawn with about 2000 points, its spikes kept.
    let long: Vec<(f64, f64)> = (0..100_000)
        .map(|i| (i as f64, if i == 5_000 { 9.0 } else { 1.0 }))
        .collect();
    let thinned = cbwloss::viz::thin(long);
    assert!(
        thinned.len() <= cbwloss::viz::MAX_DRAWN_POINTS + 2,
        "{}",
        thinned.len()
    );
    assert!(thinned.contains(&(5_000.0, 9.0)));
    assert!(thinned.windows(2).all(|w| w[0].0 < w[1].0));
    let started = std::time::Instant::now();
    let big = loss_figure(&LossCurveData {
        run: "long".into(),
        train: (0..100_000)
            .map(|i| (i, 1.0 + (i % 7) as f32 * 0.1))
            .collect(),
        learning_rate: (0..=400).map(|i| (i * 250, 1e-4)).collect(),
        ..Default::default()
    });
    let svg = big.to_svg().expect("svg");
    big.render().expect("png");
    assert!(svg.len() < 600_000, "{} bytes", svg.len());
    assert!(
        started.elapsed().as_secs_f64() < 10.0,
        "{:?}",
        started.elapsed()
    );
    assert!(loss.title.contains("98th percentile"), "{}", loss.title);
}

#[test]
fn learning_curve_data_has_references_and_legends() {
    let fig = learning_curve_figure(&LearningCurveData {
        run: "demo".into(),
        test_abs_rel: vec![(10, 0.4), (20, 0.3)],
        val_abs_rel: vec![(10, 0.35)],
        prior_abs_rel: Some(0.25),
        ate: vec![(10, 0.05), (20, 0.03)],
        mean_odometry_ate: Some(0.02),
    });
    assert_eq!(fig.title, "demo: learning curve");
    let (depth, pose) = (&fig.rows[0].charts[0], &fig.rows[1].charts[0]);
    assert_eq!(depth.x.label, "step");
    assert_eq!((depth.x.lo, depth.x.hi), (0.0, 20.0));
    assert_eq!(depth.y.label, "AbsRel");
    assert_eq!(pose.y.label, "ATE (m)");
    let labels = |c: &ChartSpec| -> Vec<String> {
        c.series.iter().filter_map(|s| s.label.clone()).collect()
    };
    assert_eq!(
        labels(depth),
        [
            "per-pixel-mean prior, test",
            "test (held-out sequences)",
            "validation"
        ]
    );
    assert_eq!(labels(pose), ["mean odometry, test", "CameraNet, test"]);
    // The references are dashed lines across the whole x range, inside the y range.
    assert_eq!(depth.series[0].stroke, Stroke::Dashed);
    assert_eq!(depth.series[0].points, [(0.0, 0.25), (20.0, 0.25)]);
    assert!(depth.y.lo <= 0.25 && depth.y.hi >= 0.4);
    assert!(pose.y.lo <= 0.02 && pose.y.hi >= 0.05);
    assert_eq!(depth.series[2].stroke, Stroke::Markers(Marker::Square));
}

#[test]
fn trajectory_axes_are_metres_with_equal_aspect_and_marked_ends() {
    let gt: Vec<[f64; 3]> = (0..10).map(|i| [0.0, 0.0, i as f64]).collect();
    let pred: Vec<[f64; 3]> = (0..10)
        .map(|i| [0.1 * i as f64, 0.0, 0.9 * i as f64])
        .collect();
    let fig = trajectory_figure(&gt, &pred, 400, "m");
    let c = &fig.rows[0].charts[0];
    assert!(c.equal_aspect);
    assert_eq!(c.x.label, "x (m), right");
    assert_eq!(c.y.label, "z (m), forward");
    let labels: Vec<&str> = c.series.iter().filter_map(|s| s.label.as_deref()).collect();
    assert_eq!(labels, ["ground truth", "prediction", "start", "end"]);
    assert_eq!(c.series[2].points, [(0.0, 0.0), (0.0, 0.0)]);
    assert_eq!(c.series[3].points, [(0.0, 9.0), (0.9, 8.1)]);
    assert_eq!(c.series[3].stroke, Stroke::Markers(Marker::Square));
    // As drawn: one metre as long on both axes, the same tick step on both.
    let (pw, ph) = plot_size(400, 400);
    let eq = c.equalised(pw, ph);
    let (ux, uy) = ((eq.x.hi - eq.x.lo) / pw, (eq.y.hi - eq.y.lo) / ph);
    assert!((ux - uy).abs() < 1e-9 * ux, "{ux} vs {uy}");
    assert_eq!(eq.x.tick_step, eq.y.tick_step);
    assert!(eq.x.lo <= 0.0 && eq.x.hi >= 0.9 && eq.y.lo <= 0.0 && eq.y.hi >= 9.0);
    // Only a prediction (cbw infer pose): no ground-truth entry.
    let alone = trajectory_figure(&[], &pred, 400, "model units");
    let c = &alone.rows[0].charts[0];
    assert_eq!(c.series[0].label.as_deref(), Some("prediction"));
    assert_eq!(c.x.label, "x (model units), right");
}

#[test]
fn the_legend_goes_where_the_data_is_not() {
    let spec = |points: Vec<(f64, f64)>| ChartSpec {
        title: String::new(),
        x: Axis::new("x", 0.0, 10.0, 5, false),
        y: Axis::new("y", 0.0, 10.0, 5, false),
        series: vec![Series::new(
            "s",
            points,
            [0, 0, 0],
            Stroke::Line {
                width: 2,
                alpha: 1.0,
            },
        )],
        legend: LegendAt::Auto,
        equal_aspect: false,
    };
    // A falling loss: high on the left, low on the right; the upper right is free.
    assert_eq!(
        quietest_corner(&spec(vec![(0.0, 10.0), (2.0, 3.0), (10.0, 1.0)])),
        LegendAt::UpperRight
    );
    // Data in every corner: the legend goes up top and the y axis rises to make room for it.
    let busy = spec(vec![
        (0.0, 0.0),
        (0.0, 10.0),
        (10.0, 10.0),
        (10.0, 0.0),
        (0.0, 0.0),
    ]);
    let (raised, corner) = cbwloss::viz::place_legend(&busy, 600.0, 200.0);
    assert!(matches!(corner, LegendAt::UpperRight | LegendAt::UpperLeft));
    let (_, bh) = cbwloss::viz::legend_box(&busy, 600.0, 200.0).expect("a legend");
    assert!(raised.y.hi > 10.0 && raised.y.lo == 0.0, "{:?}", raised.y);
    assert!(((raised.y.hi - 10.0) / raised.y.hi - bh).abs() < 1e-9);
    // A free corner: nothing moves.
    let free = spec(vec![(0.0, 10.0), (2.0, 3.0), (10.0, 1.0)]);
    assert_eq!(
        cbwloss::viz::place_legend(&free, 600.0, 200.0),
        (free.clone(), LegendAt::UpperRight)
    );
    // A rising line: the lower right and upper left are free; upper first.
    assert_eq!(
        quietest_corner(&spec(vec![(0.0, 0.0), (10.0, 10.0)])),
        LegendAt::UpperLeft
    );
}

#[test]
fn charts_are_drawn_with_text_and_as_svg() {
    let fig = loss_figure(&small_loss_data());
    let png = fig.render().expect("render");
    assert_eq!((png.width, png.height), (800, fig.height() as usize));
    assert_eq!(fig.height(), 30 + 330 + 240 + 170);
    // Not blank: the data's colours, anti-aliased text and lines; dark text and axes.
    assert!(distinct_colours(&png) > 50, "{}", distinct_colours(&png));
    assert!(dark_pixels(&png) > 1500, "{}", dark_pixels(&png));
    let svg = fig.to_svg().expect("svg");
    assert!(svg.starts_with("<svg") && svg.contains("tiny-run: training") && svg.contains("step"));
    // The tick numbers are in it as text.
    assert!(
        svg.contains(">\n0.8\n<") || svg.contains(">0.8<"),
        "{svg:.2000}"
    );
    // Written atomically, PNG and SVG side by side.
    let dir = tempfile::tempdir().expect("tempdir");
    fig.save(&dir.path().join("loss.png")).expect("save");
    assert!(dir.path().join("loss.png").exists() && dir.path().join("loss.svg").exists());
    let traj = cbwloss::viz::trajectory_plot(
        &[[0.0, 0.0, 0.0], [1.0, 0.0, 2.0]],
        &[[0.0, 0.0, 0.0], [1.1, 0.0, 2.1]],
        300,
    )
    .expect("trajectory");
    assert_eq!((traj.width, traj.height), (300, 300));
    assert!(dark_pixels(&traj) > 500);
}

#[test]
fn titled_panels_and_composites_say_what_they_show() {
    let bare = Picture::from_scalar(64, 160, &vec![0.5; 64 * 160], 0.0, 1.0, cbwloss::viz::gray);
    // A title strip above: one line of text and its padding.
    let titled = bare.titled("occlusion: 0.0 % occluded");
    assert_eq!(titled.width, bare.width);
    assert_eq!(titled.height, bare.height + LINE_PX + 4);
    let strip = Picture {
        height: LINE_PX + 4,
        width: titled.width,
        rgb: titled.rgb[..(LINE_PX + 4) * titled.width * 3].to_vec(),
    };
    assert!(dark_pixels(&strip) > 30, "no text in the title strip");
    // A long title wraps onto more lines instead of running off the panel.
    let long = bare.titled("occlusion: not computed (this run's loss has no λocc)");
    assert!(
        long.height >= bare.height + 2 * LINE_PX + 4,
        "{}",
        long.height
    );
    // A colour bar below: the gradient with its ends, and the label.
    let barred = bare.with_colour_bar(&ColourBar::linear(
        cbwloss::viz::hot,
        0.0,
        0.5,
        true,
        "AbsRel",
    ));
    assert!(barred.height > bare.height + LINE_PX);
    assert!(distinct_colours(&barred) > 30);
    // A composite row: narrow panels scaled up, framed, titles and bars lined up.
    let panels = vec![
        Panel::new("input", bare.clone()),
        Panel::new(
            "predicted depth, a title long enough to wrap onto two lines",
            bare.clone(),
        )
        .with_bar(ColourBar::depth(0.5, "m")),
        Panel::new(
            "occlusion: not computed (this run's loss has no λocc)",
            bare.clone(),
        ),
    ];
    let comp = composite(&panels, 3);
    let k = MIN_PANEL_WIDTH.div_ceil(160);
    assert_eq!(k, 2);
    // Three framed panels of 2·160 + 2 with 2-pixel gaps.
    assert_eq!(comp.width, 3 * (160 * k + 2) + 2 * 2);
    assert!(comp.height > 64 * k + 2 + 2 * LINE_PX + LINE_PX);
    // Two rows of two (the last filled with white) line up too.
    let grid = composite(&panels[..3], 2);
    assert_eq!(grid.width, 2 * (160 * k + 2) + 2);
    // A wide panel is not scaled.
    let wide = Picture::from_scalar(10, 400, &vec![0.0; 4000], 0.0, 1.0, cbwloss::viz::gray);
    let one = composite(&[Panel::new("wide", wide)], 1);
    assert_eq!(one.width, 402);
}

#[test]
fn the_embedded_font_is_small_and_renamed() {
    let font = include_bytes!("../../assets/fonts/cbw-plot-sans.ttf");
    assert!(font.len() < 64 * 1024, "{}", font.len());
    // The name table (UTF-16BE) names the font CbwPlot Sans, not Bitstream Vera Sans.
    let utf16 = |s: &str| -> Vec<u8> { s.encode_utf16().flat_map(|u| u.to_be_bytes()).collect() };
    let has = |s: &str| font.windows(2 * s.len()).any(|w| w == utf16(s).as_slice());
    assert!(has("CbwPlot Sans"), "renamed");
    assert!(!has("Bitstream Vera Sans"));
    let licence = include_str!("../../assets/fonts/LICENSE-DejaVu.txt");
    assert!(licence.contains("Bitstream Vera"));
}
