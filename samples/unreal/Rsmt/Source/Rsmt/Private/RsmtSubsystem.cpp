#include "RsmtSubsystem.h"

#include "Async/Async.h"
#include "Async/ParallelFor.h"
#include "Engine/World.h"
#include "RsmtCharacterComponent.h"
#include "RsmtModule.h"
#include "RsmtSettings.h"
#include "Stats/Stats.h"

DEFINE_LOG_CATEGORY_STATIC(LogRsmtWorld, Log, All);

/// Loads the bundle at Path (empty: the built-in model). Runs on a thread-pool thread: the
/// library's error message is per thread, so it is read here.
static FRsmtLoadedModel LoadModel(const FString& Path, uint32 Weights)
{
	FRsmtLoadedModel Out;
	rsmt::Result<rsmt::Model> Loaded = Path.IsEmpty()
		? rsmt::Model::load_default(Weights)
		: rsmt::Model::load(std::string(TCHAR_TO_UTF8(*Path)), Weights);
	if (Loaded)
	{
		Out.Handle = MoveTemp(Loaded).value().release();
	}
	else
	{
		Out.Error = UTF8_TO_TCHAR(Loaded.error().message().c_str());
	}
	return Out;
}

bool URsmtSubsystem::DoesSupportWorldType(const EWorldType::Type WorldType) const
{
	return WorldType == EWorldType::Game || WorldType == EWorldType::PIE;
}

void URsmtSubsystem::Initialize(FSubsystemCollectionBase& Collection)
{
	Super::Initialize(Collection);
	if (!FRsmtModule::IsLibraryReady())
	{
		return;
	}
	const URsmtSettings* Settings = GetDefault<URsmtSettings>();
	const FString Path = Settings->ModelPath();
	const uint32 Weights = static_cast<uint32>(Settings->Weights);
	// Tens to hundreds of milliseconds: off the game thread.
	Loading = Async(EAsyncExecution::ThreadPool, [Path, Weights]() { return LoadModel(Path, Weights); });
}

void URsmtSubsystem::FinishLoad()
{
	const FRsmtLoadedModel Loaded = Loading.Get();
	Loading.Reset();
	TArray<TObjectPtr<URsmtCharacterComponent>> Ready = MoveTemp(Waiting);
	Waiting.Reset();
	if (!Loaded.Handle)
	{
		const URsmtSettings* Settings = GetDefault<URsmtSettings>();
		UE_LOG(LogRsmtWorld, Error, TEXT("rsmt: cannot load the model %s: %s; %d characters stay still"),
			*Settings->ModelPath(), *Loaded.Error, Ready.Num());
		return;
	}
	Model = rsmt::Model::adopt(Loaded.Handle);
	for (URsmtCharacterComponent* Component : Ready)
	{
		if (IsValid(Component))
		{
			Component->StartCharacter();
		}
	}
}

void URsmtSubsystem::Deinitialize()
{
	if (Loading.IsValid())
	{
		// Waits for the task; the model it loaded is not wanted any more.
		const FRsmtLoadedModel Loaded = Loading.Get();
		Loading.Reset();
		rsmt_destroy_model(Loaded.Handle);
	}
	Waiting.Reset();
	for (int32 i = Members.Num() - 1; i >= 0; i--)
	{
		if (Members[i])
		{
			Members[i]->Detach();
		}
	}
	Members.Reset();
	Model.reset();
	Super::Deinitialize();
}

void URsmtSubsystem::WhenModelReady(URsmtCharacterComponent* Component)
{
	if (Model.id())
	{
		Component->StartCharacter();
	}
	else if (Loading.IsValid())
	{
		Waiting.AddUnique(Component);
	}
}

void URsmtSubsystem::Join(URsmtCharacterComponent* Component, const rsmt::Character& Character)
{
	Members.Add(Component);
	Characters.add(Character);
}

void URsmtSubsystem::Leave(URsmtCharacterComponent* Component, rsmt_character Character)
{
	Waiting.Remove(Component);
	Members.Remove(Component);
	Characters.remove(Character);
}

void URsmtSubsystem::Tick(float DeltaTime)
{
	if (Loading.IsValid() && Loading.IsReady())
	{
		FinishLoad();
	}
	if (!Model.id())
	{
		return;
	}
	// On the task graph's workers (a batch job's parts through ParallelFor), or on this thread;
	// the poses are the same to the bit.
	const std::vector<rsmt_character> Failed = GetDefault<URsmtSettings>()->bParallelStep
		? Characters.advance_parallel(DeltaTime, [](uint32_t Parts, const auto& Run)
			{
				ParallelFor(static_cast<int32>(Parts), [&Run](int32 Part) { Run(static_cast<uint32_t>(Part)); });
			})
		: Characters.advance(DeltaTime);
	for (rsmt_character C : Failed)
	{
		UE_LOG(LogRsmtWorld, Warning, TEXT("rsmt: character %llx did not advance"), static_cast<unsigned long long>(C));
	}
}

TStatId URsmtSubsystem::GetStatId() const
{
	RETURN_QUICK_DECLARE_CYCLE_STAT(URsmtSubsystem, STATGROUP_Tickables);
}
